"""Fixed-step integrators over pytrees. They know nothing about multirotors."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

from hexajax.fusion import share
from hexajax.modes import INTEGRATORS

Derivative = Callable[[Any], Any]


def _axpy(a, x, y):
    return jax.tree.map(lambda xi, yi: yi + a * xi, x, y)


def euler(f: Derivative, x: Any, dt: float) -> Any:
    """Explicit Euler step of ``dx/dt = f(x)``."""
    return _axpy(dt, f(x), x)


def rk4(f: Derivative, x: Any, dt: float) -> Any:
    """Classical 4th-order Runge–Kutta step of ``dx/dt = f(x)`` (inputs held over the step).

    The four stages run as a length-4 ``lax.scan``: the loop boundary makes XLA materialise each
    stage once, where a straight-line version gets each stage re-fused (recomputed) into every
    state component that depends on it (≈2× slower on CPU, measured).
    """
    return rk4_with_output(lambda y: (f(y), ()), x, dt)[0]


def rk4_with_output(f: Callable[[Any], tuple[Any, Any]], x: Any, dt: float) -> tuple[Any, Any]:
    """``rk4`` of ``f`` returning (dx/dt, output), and the output at ``x`` (the first stage's):
    what a caller needs at the step's start comes from the stages' one trace of ``f``."""
    dtype = jax.tree.leaves(x)[0].dtype
    nodes = jnp.array([0.0, 0.5, 0.5, 1.0], dtype)
    weights = jnp.array([1.0, 2.0, 2.0, 1.0], dtype) / 6.0

    def stage(carry, coeffs):
        k_prev, total = carry
        node, weight = coeffs
        k, output = f(share(_axpy(node * dt, k_prev, x)))
        return (k, _axpy(weight, k, total)), output

    zeros = jax.tree.map(jnp.zeros_like, x)
    (_, total), outputs = jax.lax.scan(stage, (zeros, zeros), (nodes, weights))
    return _axpy(dt, total, x), jax.tree.map(lambda o: o[0], outputs)


def get_integrator(name: str) -> Callable[[Derivative, Any, float], Any]:
    if name == "rk4":
        return rk4
    if name == "euler":
        return euler
    raise ValueError(f"integrator: unknown {name!r}; allowed: {', '.join(INTEGRATORS)}")
