"""A small box-constrained quadratic program, solved by a primal active-set method in a fixed
number of iterations, unrolled on scalars (vmappable, fused by XLA, no LAPACK calls):

    minimise ½ xᵀ H x − cᵀ x   subject to   lo ≤ x ≤ hi        (H symmetric positive definite)

The control-allocation use (``hexajax.allocation``) follows Härkegård, "Efficient active set
algorithms for solving constrained least squares problems in aircraft control allocation",
IEEE CDC 2002: each iteration solves the equality-constrained problem on the free variables,
then either steps to the first bound it hits (adding it to the working set) or, at the
sub-problem's optimum, releases the fixed variable with the most negative multiplier. Each
iteration adds or removes one bound: from a cold start (the clipped unconstrained minimiser)
8 iterations solve every random allocation problem of ``tests/test_allocation_qp.py`` exactly
(checked against an exhaustive search of every working set). In a control loop the solver is
warm-started from the previous period's solution and working set, as Härkegård recommends:
when the working set does not change, one iteration solves the problem exactly; after a change
the iterate stays feasible and converges over the next periods.

Matrices are nested tuples of scalars: ``H[i][j]``. The solution is piecewise smooth in (H, c):
gradients are exact away from the points where the working set changes.
"""

from __future__ import annotations

import functools
from typing import Any

import jax.numpy as jnp

from hexajax.fusion import share


def _solve_spd(a, b):
    """x with a x = b for an SPD matrix (nested tuples), by an unrolled Cholesky factorisation."""
    n = len(b)
    low: list[list[Any]] = [[0.0] * n for _ in range(n)]
    for j in range(n):
        d = a[j][j] - sum(low[j][k] * low[j][k] for k in range(j))
        low[j][j] = jnp.sqrt(jnp.maximum(d, 1e-30))
        for i in range(j + 1, n):
            low[i][j] = (a[i][j] - sum(low[i][k] * low[j][k] for k in range(j))) / low[j][j]
        # Each column feeds every later one: stored once (hexajax.fusion), not recomputed.
        column = tuple(low[i][j] for i in range(j, n))
        for i in range(j, n):
            low[i][j] = column[i - j]
    y = [0.0] * n
    for i in range(n):
        y[i] = (b[i] - sum(low[i][k] * y[k] for k in range(i))) / low[i][i]
    x = [0.0] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum(low[k][i] * x[k] for k in range(i + 1, n))) / low[i][i]
    return tuple(x)


def _first(flags):
    """One-hot of the first True among boolean scalars."""
    taken, out = jnp.zeros((), bool), []
    for f in flags:
        out.append(f & ~taken)
        taken = taken | f
    return out


def subproblem(h, c, x, fixed):
    """The minimiser with the ``fixed`` variables held at their values in ``x``."""
    n = len(c)
    a = [
        [jnp.where(fixed[i] | fixed[j], float(i == j), h[i][j]) for j in range(n)] for i in range(n)
    ]
    b = [
        jnp.where(
            fixed[i], x[i], c[i] - sum(jnp.where(fixed[j], h[i][j] * x[j], 0.0) for j in range(n))
        )
        for i in range(n)
    ]
    return _solve_spd(a, b)


def cold_start(h, c, lo, hi):
    """(x, at_lo, at_hi): the unconstrained minimiser clipped into the box, and the bounds it
    was clipped to."""
    n = len(c)
    x = tuple(jnp.clip(v, lo[i], hi[i]) for i, v in enumerate(subproblem(h, c, lo, [False] * n)))
    at_lo = tuple(x[i] <= lo[i] for i in range(n))
    return x, at_lo, tuple((x[i] >= hi[i]) & ~at_lo[i] for i in range(n))


def solve(h, c, lo, hi, iterations: int, start=None, locked=None, tol: float = 1e-9):
    """(x, converged, state, proposal): the active-set iterate after ``iterations`` steps,
    whether it satisfies the optimality conditions (to ``tol``, relative to the largest |c|),
    the state (x, at_lo, at_hi) to warm-start the next problem from, and the last sub-problem's
    minimiser clipped into the box (equal to x when converged; closer to the unconstrained
    optimum than x when the last step was blocked). ``start``: such a state, feasible
    for (lo, hi) (default: ``cold_start``). ``locked``: n booleans, variables held at their lower
    bound whatever the multipliers say (a rotor switched off)."""
    n = len(c)
    x, at_lo, at_hi = start if start is not None else cold_start(h, c, lo, hi)
    if locked is not None:
        x = tuple(jnp.where(locked[i], lo[i], x[i]) for i in range(n))
        at_lo = tuple(at_lo[i] | locked[i] for i in range(n))
        at_hi = tuple(at_hi[i] & ~locked[i] for i in range(n))
    else:
        locked = (jnp.zeros((), bool),) * n
    at_lo, at_hi = list(at_lo), list(at_hi)
    scale = tol * (sum(jnp.abs(v) for v in c) + 1e-30)
    converged = jnp.zeros((), bool)
    for _ in range(iterations):
        fixed = [at_lo[i] | at_hi[i] for i in range(n)]
        target = subproblem(h, c, x, fixed)
        step = [target[i] - x[i] for i in range(n)]
        proposal = tuple(jnp.clip(target[i], lo[i], hi[i]) for i in range(n))
        # Ratio test over the free variables: how far towards the target stays inside the box.
        ratios = []
        for i in range(n):
            room = jnp.where(step[i] < 0, lo[i] - x[i], hi[i] - x[i])
            moving = ~fixed[i] & (jnp.abs(step[i]) > 0)
            safe = jnp.where(moving, step[i], 1.0)
            ratios.append(jnp.where(moving, jnp.clip(room / safe, 0.0, jnp.inf), jnp.inf))
        alpha = jnp.minimum(1.0, ratios[0])
        for ratio in ratios[1:]:
            alpha = jnp.minimum(alpha, ratio)
        blocked = alpha < 1.0
        hit = _first([blocked & (r <= alpha) for r in ratios])
        x = tuple(x[i] + alpha * step[i] for i in range(n))
        # Multipliers of the fixed bounds at the sub-problem's optimum (gradient Hx − c).
        grad = [sum(h[i][j] * x[j] for j in range(n)) - c[i] for i in range(n)]
        mult = [jnp.where(at_lo[i], grad[i], -grad[i]) for i in range(n)]
        releasable = [fixed[i] & ~locked[i] for i in range(n)]
        worst = functools.reduce(
            jnp.minimum, [jnp.where(releasable[i], mult[i], jnp.inf) for i in range(n)]
        )
        release = _first(
            [~blocked & releasable[i] & (mult[i] <= worst) & (worst < -scale) for i in range(n)]
        )
        converged = ~blocked & ~(worst < -scale)
        at_lo = [(at_lo[i] | (hit[i] & (step[i] < 0))) & ~release[i] for i in range(n)]
        at_hi = [(at_hi[i] | (hit[i] & (step[i] > 0))) & ~release[i] for i in range(n)]
        # Snap the variables that joined the working set onto their bound (no round-off inside).
        x = tuple(jnp.where(at_lo[i], lo[i], jnp.where(at_hi[i], hi[i], x[i])) for i in range(n))
        x = share(x)
    return x, converged, (x, tuple(at_lo), tuple(at_hi)), proposal
