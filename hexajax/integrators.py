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
    dtype = jax.tree.leaves(x)[0].dtype
    nodes = jnp.array([0.0, 0.5, 0.5, 1.0], dtype)
    weights = jnp.array([1.0, 2.0, 2.0, 1.0], dtype) / 6.0

    def stage(carry, coeffs):
        k_prev, total = carry
        node, weight = coeffs
        k = f(share(_axpy(node * dt, k_prev, x)))
        return (k, _axpy(weight, k, total)), None

    zeros = jax.tree.map(jnp.zeros_like, x)
    (_, total), _ = jax.lax.scan(stage, (zeros, zeros), (nodes, weights))
    return _axpy(dt, total, x)


def get_integrator(name: str) -> Callable[[Derivative, Any, float], Any]:
    if name == "rk4":
        return rk4
    if name == "euler":
        return euler
    raise ValueError(f"integrator: unknown {name!r}; allowed: {', '.join(INTEGRATORS)}")
