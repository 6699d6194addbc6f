"""CMA-ES (μ/μ_w, λ) with rank-one and rank-μ updates, after Hansen's tutorial (arXiv:1604.00772,
"The CMA Evolution Strategy: A Tutorial", Table 1 defaults) and its reference ``purecma``.

Pure JAX functions of a state pytree (``CMAState``): ``ask(state, key)`` draws a population,
``tell(state, x, cost)`` updates from its costs. A careful implementation rather than a
dependency: evosax pulls in flax, orbax and the Google Cloud client libraries, and pycma's
state can only be saved by pickling, whereas here the whole state is a handful of arrays that a
checkpoint writes to .npz and reads back exactly, and a ``--batch`` tune vmaps the update.
Minimises; the whole population is evaluated in one vmapped call between ask and tell.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from hexajax.errors import ConfigError
from hexajax.fields import declared
from hexajax.schema import read_integer, show

EIGEN_FLOOR = 1e-20  # eigenvalues of C below this are round-off: kept off zero and negatives


def _eigen(cov):
    """(B, √D) of C = B D Bᵀ, the eigenvalues floored (a rows-broadcast (1, n))."""
    vals, vecs = jnp.linalg.eigh(cov)
    return vecs, jnp.sqrt(jnp.maximum(vals, EIGEN_FLOOR))[None, :]


def popsize_field(hi: int, doc: str):
    """A config's population size: 0 (λ's default) or 2 to ``hi`` (one candidate has no rank,
    and μ = ⌊λ/2⌋ would be none)."""
    accepted = f"0 (CMA-ES's default) or an integer from 2 to {hi}"
    return declared(0, 0, hi, doc=doc, parse=_popsize, accepted=accepted)


def _popsize(table, key, where, spec):
    try:
        value = read_integer(table, key, where, None, 0, int(spec.hi))
    except ConfigError:
        value = None
    if value == 1:
        raise ConfigError(f"{where}{key}: 1 candidate cannot be ranked; allowed: {spec.accepted}")
    if value is None:
        raise ConfigError(f"{where}{key}: must be {spec.accepted}, got {show(table[key])}")
    return value


class CMAState(NamedTuple):
    mean: jax.Array  # (n,)
    sigma: jax.Array  # step size
    cov: jax.Array  # (n, n)
    path_c: jax.Array  # evolution path of C
    path_sigma: jax.Array  # conjugate evolution path of σ
    generation: jax.Array  # int32


@dataclasses.dataclass(frozen=True)
class CMAES:
    """Strategy constants for dimension n (population λ = 4 + ⌊3 ln n⌋ unless given)."""

    n: int
    popsize: int = 0

    def __post_init__(self):
        if self.popsize == 1:
            raise ValueError("CMA-ES needs a population of 2 or more (0: the default)")

    @property
    def lam(self) -> int:
        return self.popsize or 4 + int(3 * math.log(self.n))

    @functools.cached_property
    def _constants(self):
        n, lam = self.n, self.lam
        mu = lam // 2
        w = math.log((lam + 1) / 2) - np.log(np.arange(1, mu + 1))
        w = w / w.sum()
        mueff = 1.0 / np.sum(w**2)
        cc = (4 + mueff / n) / (n + 4 + 2 * mueff / n)
        cs = (mueff + 2) / (n + mueff + 5)
        c1 = 2 / ((n + 1.3) ** 2 + mueff)
        cmu = min(1 - c1, 2 * (mueff - 2 + 1 / mueff) / ((n + 2) ** 2 + mueff))
        damps = 1 + 2 * max(0.0, math.sqrt((mueff - 1) / (n + 1)) - 1) + cs
        chi_n = math.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n * n))
        return mu, w, mueff, cc, cs, c1, cmu, damps, chi_n

    def init(self, mean, sigma: float) -> CMAState:
        mean = jnp.asarray(mean)
        n, dtype = self.n, mean.dtype
        zeros = jnp.zeros(n, dtype)
        return CMAState(
            mean, jnp.asarray(sigma, dtype), jnp.eye(n, dtype=dtype), zeros, zeros, jnp.int32(0)
        )

    def ask(self, state: CMAState, key: jax.Array) -> jax.Array:
        """(λ, n) candidates x = m + σ B D z."""
        vecs, root = _eigen(state.cov)
        scale = vecs * root
        z = jax.random.normal(key, (self.lam, self.n), state.mean.dtype)
        return state.mean[None, :] + state.sigma * z @ scale.T

    def tell(self, state: CMAState, x: jax.Array, cost: jax.Array) -> CMAState:
        """Update from candidates ``x`` (λ, n) and their costs (λ,); non-finite costs rank last."""
        mu, w, mueff, cc, cs, c1, cmu, damps, chi_n = self._constants
        w = jnp.asarray(w, x.dtype)
        cost = jnp.where(jnp.isfinite(cost), cost, jnp.inf)
        order = jnp.argsort(cost, stable=True)[:mu]
        old = state.mean
        y = (x[order] - old[None, :]) / state.sigma  # (μ, n)
        step = w @ y
        mean = old + state.sigma * step
        vecs, root = _eigen(state.cov)
        inv_sqrt = (vecs / root) @ vecs.T
        g = state.generation + 1
        ps = (1 - cs) * state.path_sigma + math.sqrt(cs * (2 - cs) * mueff) * inv_sqrt @ step
        norm_ps = jnp.linalg.norm(ps)
        hsig = norm_ps / jnp.sqrt(1 - (1 - cs) ** (2.0 * g)) / chi_n < 1.4 + 2 / (self.n + 1)
        hsig = hsig.astype(x.dtype)
        pc = (1 - cc) * state.path_c + hsig * math.sqrt(cc * (2 - cc) * mueff) * step
        rank_mu = (y.T * w[None, :]) @ y
        cov = (
            (1 - c1 - cmu + (1 - hsig) * c1 * cc * (2 - cc)) * state.cov
            + c1 * jnp.outer(pc, pc)
            + cmu * rank_mu
        )
        cov = (cov + cov.T) / 2
        sigma = state.sigma * jnp.exp(jnp.minimum(1.0, (cs / damps) * (norm_ps / chi_n - 1)))
        return CMAState(mean, sigma, cov, pc, ps, g)
