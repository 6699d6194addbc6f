"""Discrete low-pass filters of the autopilot software, each written once: the second-order
Butterworth biquad of PX4's ``LowPassFilter2p`` (bilinear transform with pre-warping, direct
form II) and the first-order ``AlphaFilter``. Coefficients are traced (cutoffs can be tuned)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp


def butterworth(cutoff_hz, dt) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array, jax.Array]:
    """(b0, b1, b2, a1, a2) of the 2nd-order Butterworth low-pass at ``cutoff_hz`` for the
    sample period ``dt`` [s]; the caller keeps the cutoff inside (0, Nyquist)."""
    ohm = jnp.tan(math.pi * cutoff_hz * dt)
    c = 1.0 + 2.0 * math.cos(math.pi / 4) * ohm + ohm * ohm
    b0 = ohm * ohm / c
    a1 = 2.0 * (ohm * ohm - 1.0) / c
    a2 = (1.0 - 2.0 * math.cos(math.pi / 4) * ohm + ohm * ohm) / c
    return b0, 2.0 * b0, b0, a1, a2


def biquad_step(coeffs: tuple, state: tuple, x):
    """One direct form II step; ``state`` (d1, d2). Returns (state, output)."""
    b0, b1, b2, a1, a2 = coeffs
    d1, d2 = state
    d0 = x - a1 * d1 - a2 * d2
    return (d0, d1), b0 * d0 + b1 * d1 + b2 * d2


def biquad_at_rest(coeffs: tuple, x) -> tuple:
    """The state whose output is ``x`` for ever for the constant input ``x`` (unit DC gain)."""
    _, _, _, a1, a2 = coeffs
    d = x / (1.0 + a1 + a2)
    return (d, d)


def alpha(cutoff_hz, dt):
    """PX4's ``AlphaFilter`` weight dt / (dt + τ), τ = 1/(2π f); 1 (no filter) at f = 0."""
    tau = 1.0 / (2.0 * math.pi * jnp.maximum(cutoff_hz, 1e-6))
    return jnp.where(cutoff_hz > 0, dt / (dt + tau), 1.0)
