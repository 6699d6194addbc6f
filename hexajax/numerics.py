"""Small numerical helpers with gradients that stay finite where the plain op's would not."""

from __future__ import annotations

import jax.numpy as jnp


def safe_sqrt(x, eps: float = 1e-12):
    """√x for x ≥ 0 with a zero (not infinite) gradient at 0."""
    positive = x > eps
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, x, 1.0)), 0.0)


def safe_divide(num, den, eps: float = 1e-12, fill=jnp.inf):
    """num/den where |den| > eps, else ``fill``; no NaN in value or gradient."""
    ok = jnp.abs(den) > eps
    return jnp.where(ok, num / jnp.where(ok, den, 1.0), fill)
