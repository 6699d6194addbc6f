"""Adversarial worst cases through the gradient: projected gradient ascent of each member's cost
on its continuous scenario parameters inside the envelope, many starts vmapped.

The parameters are the flown inertia and mass scales, the gust amplitude, the Dryden intensity,
the shear and the flown rotor thrust and motor time-constant scales (``PARAMETERS``; an axis
whose range is a point stays there: its gradient is 0), each mapped from u ∈ [0, 1] onto the
envelope's range. Every start is an envelope draw (its fault set, onset and sensor preset stay
fixed: a fault onset has no useful derivative for an abrupt fault). One step is ``u ← clip(u +
step · sign(∂J/∂u), 0, 1)`` (the sign makes a step of the same size on every axis: costs are
steep near instability and flat elsewhere); each start keeps the first crash it reaches, else
the most expensive point it has visited. A crash is detected by the flight itself, so a start
that crashes is a counterexample to the gains whatever its gradient.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from hexajax import ensemble, interrupt, sharding
from hexajax.metrics import CRASH_REASONS
from hexajax.rollout import ensemble_rollout
from tuning import envelope as env_mod
from tuning.objective import CostWeights, as_weighting, member_costs

PARAMETERS = (
    "inertia_scale",
    "mass_scale",
    "gust_m_s",
    "turbulence_w20",
    "shear_w20",
    "thrust_scale",
    "motor_lag_scale",
)
DEFAULT_WEIGHTS = CostWeights()
ADVERSARY_STREAM = 9_000_011  # noise keys of the starts: no tuning split or certification shares


@dataclasses.dataclass(frozen=True)
class Budget:
    starts: int = 64  # vmapped ascents
    steps: int = 8  # gradient steps per start
    step: float = 0.15  # in u (a share of each range)


def _apply(scenario, u, ranges):
    """The stacked scenarios with the parameters u (N, 7) ∈ [0, 1] mapped onto ``ranges``
    ((name, (low, high)) pairs)."""
    ranges = dict(ranges)
    lo = jnp.asarray([ranges[p][0] for p in PARAMETERS])
    hi = jnp.asarray([ranges[p][1] for p in PARAMETERS])
    x = lo[None, :] + (hi - lo)[None, :] * u
    inertia, mass, gust, turbulence, shear, thrust, lag = (x[:, i] for i in range(len(PARAMETERS)))
    wind = dataclasses.replace(
        scenario.wind,
        gust_amplitude=jnp.asarray(scenario.wind.gust_amplitude).at[:, 0].set(gust),
        turbulence_w20=turbulence,
        shear_w20=shear,
    )
    return dataclasses.replace(
        scenario,
        wind=wind,
        mass_scale=mass,
        inertia_scale=jnp.repeat(inertia[:, None], 3, axis=1),
        thrust_scale=thrust,
        motor_lag_scale=lag,
    )


@functools.partial(jax.jit, static_argnames=("ranges",))
def _ascent_step(u, controller, vehicle, scenario, keys, step, *, ranges, weights):
    def total(u):
        metrics = ensemble_rollout(
            vehicle,
            controller,
            _apply(scenario, u, ranges),
            keys,
            batched=("key", "scenario"),
            remat=True,
        )
        costs = member_costs(metrics, weights)
        return jnp.sum(costs), (costs, metrics.crashed, metrics.crash_reason)

    (_, (costs, crashed, reason)), grad = jax.value_and_grad(total, has_aux=True)(u)
    grad = jnp.where(jnp.isfinite(grad), grad, 0.0)
    return jnp.clip(u + step * jnp.sign(grad), 0.0, 1.0), costs, crashed, reason


CHUNK = 256  # starts per compiled call: memory and the time to the next interrupt check


def chunk_size(starts: int) -> int:
    """Starts per compiled call: at most CHUNK, split evenly over the devices."""
    devices = sharding.member_devices()
    size = min(starts, CHUNK)
    return -(-size // devices) * devices


def _ascend(
    controller, vehicle, rows, flight, budget, seed, stream, ranges, weights, adjust, progress, part
):
    """The ascents of one chunk of starts: (best u, best cost, crashed, reason, start cost,
    start crashed), one row per start."""
    # Padded by repeating the last start to split evenly over the devices (dropped at the end).
    devices = sharding.member_devices()
    padded = rows.iloc[list(range(len(rows))) + [len(rows) - 1] * (-len(rows) % devices)]
    rows_all = padded.reset_index(drop=True)
    ens = ensemble.sharded(env_mod.build(flight, vehicle, rows_all, seed, stream, "adversary"))
    scenario = ens.scenario if adjust is None else adjust(ens.scenario)
    lookup = dict(ranges)
    lo = np.array([lookup[p][0] for p in PARAMETERS])
    width = np.array([max(lookup[p][1] - lookup[p][0], 1e-12) for p in PARAMETERS])
    u = (rows_all[list(PARAMETERS)].to_numpy(float) - lo) / width
    best_u, best_cost = u.copy(), np.full(len(rows_all), -np.inf)
    best_crashed = np.zeros(len(rows_all), bool)
    best_reason = np.zeros(len(rows_all), int)
    index, parts = part
    for k in range(budget.steps + 1):
        # The last pass only evaluates where the previous step went.
        new_u, costs, crashed, reason = _ascent_step(
            jnp.asarray(u),
            controller,
            vehicle,
            scenario,
            ens.keys,
            budget.step,
            ranges=ranges,
            weights=as_weighting(weights),
        )
        new_u, costs, crashed, reason = sharding.gather((new_u, costs, crashed, reason))
        if k == 0:
            start_cost, start_crashed = costs.copy(), crashed.copy()
        # A start's answer is its first crash, else its most expensive point.
        worse = ~best_crashed & (crashed | (costs > best_cost))
        best_u[worse], best_cost[worse] = u[worse], costs[worse]
        best_crashed[worse], best_reason[worse] = crashed[worse], reason[worse]
        u = np.asarray(new_u)
        interrupt.check()  # a safe point after every ascent step of every chunk
        if progress is not None:
            progress(index * (budget.steps + 1) + k + 1, parts * (budget.steps + 1))
    n = len(rows)
    return (
        best_u[:n],
        best_cost[:n],
        best_crashed[:n],
        best_reason[:n],
        start_cost[:n],
        start_crashed[:n],
    )


def search(
    controller,
    vehicle,
    env: env_mod.Envelope,
    flight,
    budget: Budget = Budget(),
    seed: int = 0,
    weights: CostWeights = DEFAULT_WEIGHTS,
    adjust=None,
    progress=None,
    stream: int = ADVERSARY_STREAM,
) -> pd.DataFrame:
    """One row per start: its fixed axes, the worst parameters it reached, their cost and
    whether that flight crashed (``adjust(scenario)``: as in tuning.certify.fly). The starts
    are draws of ``stream``; a row's noise key is that of its ``seed`` column in ``stream``."""
    rows = env_mod.draw(env, budget.starts, seed, stream)
    ranges = tuple((p, tuple(map(float, getattr(env, p)))) for p in PARAMETERS)
    chunk = chunk_size(len(rows))
    parts = [
        _ascend(
            controller,
            vehicle,
            rows.iloc[i : i + chunk],
            flight,
            budget,
            seed,
            stream,
            ranges,
            weights,
            adjust,
            progress,
            (i // chunk, -(-len(rows) // chunk)),
        )
        for i in range(0, len(rows), chunk)
    ]
    best_u, best_cost, best_crashed, best_reason, start_cost, start_crashed = (
        np.concatenate(a) for a in zip(*parts)
    )
    lookup = dict(ranges)
    out = rows.copy()
    for i, p in enumerate(PARAMETERS):
        lo, hi = lookup[p]
        out[p] = lo + (hi - lo) * best_u[:, i]
    out["start_cost"], out["start_crashed"] = start_cost, start_crashed
    out["cost"], out["crashed"] = best_cost, best_crashed
    out["crash_reason"] = [CRASH_REASONS[int(r)] for r in best_reason]
    out.insert(0, "member", np.arange(len(out)))
    return out
