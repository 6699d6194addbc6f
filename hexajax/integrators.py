"""Fixed-step integrators over pytrees. They know nothing about multirotors."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax

Derivative = Callable[[Any], Any]

INTEGRATORS = ("rk4", "euler")


def _axpy(a, x, y):
    return jax.tree.map(lambda xi, yi: yi + a * xi, x, y)


def euler(f: Derivative, x: Any, dt: float) -> Any:
    """Explicit Euler step of ``dx/dt = f(x)``."""
    return _axpy(dt, f(x), x)


def rk4(f: Derivative, x: Any, dt: float) -> Any:
    """Classical 4th-order Runge–Kutta step of ``dx/dt = f(x)`` (inputs held over the step)."""
    k1 = f(x)
    k2 = f(_axpy(dt / 2, k1, x))
    k3 = f(_axpy(dt / 2, k2, x))
    k4 = f(_axpy(dt, k3, x))
    return jax.tree.map(
        lambda xi, a, b, c, d: xi + dt / 6 * (a + 2 * b + 2 * c + d), x, k1, k2, k3, k4
    )


def get_integrator(name: str) -> Callable[[Derivative, Any, float], Any]:
    if name == "rk4":
        return rk4
    if name == "euler":
        return euler
    raise ValueError(f"integrator: unknown {name!r}; allowed: {', '.join(INTEGRATORS)}")
