"""CMA-ES (μ/μ_w, λ) with rank-one and rank-μ updates, after Hansen's tutorial (arXiv:1604.00772,
"The CMA Evolution Strategy: A Tutorial", Table 1 defaults) and its reference ``purecma``.

A careful NumPy implementation rather than a dependency: evosax pulls in flax, orbax and the
Google Cloud client libraries, and pycma's state can only be saved by pickling, whereas here
the whole state is a handful of arrays that a checkpoint writes to .npz and reads back exactly.
Minimises; ask/tell interface so a whole population is evaluated in one vmapped call.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np


@dataclasses.dataclass
class CMAState:
    mean: np.ndarray  # (n,)
    sigma: float
    cov: np.ndarray  # (n, n)
    path_c: np.ndarray  # evolution path of C
    path_sigma: np.ndarray  # conjugate evolution path of σ
    generation: int = 0


@dataclasses.dataclass(frozen=True)
class CMAES:
    """Strategy constants for dimension n (population λ = 4 + ⌊3 ln n⌋ unless given)."""

    n: int
    popsize: int = 0

    @property
    def lam(self) -> int:
        return self.popsize or 4 + int(3 * math.log(self.n))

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
        n = self.n
        return CMAState(
            np.array(mean, dtype=float), float(sigma), np.eye(n), np.zeros(n), np.zeros(n)
        )

    def ask(self, state: CMAState, rng: np.random.Generator) -> np.ndarray:
        """(λ, n) candidates x = m + σ B D z."""
        vals, vecs = np.linalg.eigh(state.cov)
        scale = vecs * np.sqrt(np.maximum(vals, 1e-20))
        z = rng.standard_normal((self.lam, self.n))
        return state.mean + state.sigma * z @ scale.T

    def tell(self, state: CMAState, x: np.ndarray, cost: np.ndarray) -> CMAState:
        """Update from candidates ``x`` (λ, n) and their costs (λ,); non-finite costs rank last."""
        mu, w, mueff, cc, cs, c1, cmu, damps, chi_n = self._constants()
        cost = np.where(np.isfinite(cost), cost, np.inf)
        order = np.argsort(cost, kind="stable")[:mu]
        old = state.mean
        y = (x[order] - old) / state.sigma  # (μ, n)
        mean = old + state.sigma * (w @ y)
        vals, vecs = np.linalg.eigh(state.cov)
        inv_sqrt = vecs @ np.diag(1 / np.sqrt(np.maximum(vals, 1e-20))) @ vecs.T
        step = w @ y
        g = state.generation + 1
        ps = (1 - cs) * state.path_sigma + math.sqrt(cs * (2 - cs) * mueff) * inv_sqrt @ step
        hsig = np.linalg.norm(ps) / math.sqrt(1 - (1 - cs) ** (2 * g)) / chi_n < 1.4 + 2 / (
            self.n + 1
        )
        pc = (1 - cc) * state.path_c + hsig * math.sqrt(cc * (2 - cc) * mueff) * step
        rank_mu = (y.T * w) @ y
        cov = (
            (1 - c1 - cmu + (1 - hsig) * c1 * cc * (2 - cc)) * state.cov
            + c1 * np.outer(pc, pc)
            + cmu * rank_mu
        )
        cov = (cov + cov.T) / 2
        sigma = state.sigma * math.exp(min(1.0, (cs / damps) * (np.linalg.norm(ps) / chi_n - 1)))
        return CMAState(mean, sigma, cov, pc, ps, g)
