"""Min–max alternation: the adversary's worst cases join the training set.

Every ``every`` optimiser steps (and once before the first), the adversary of
tuning/adversary.py searches the envelope for the current gains' worst cases; the ``members``
worst of them (crashes first, then cost; controllable fault sets only: a crash hover cannot
avoid teaches the gains nothing) fill the training ensemble's adversarial slots, after the
envelope draws of the training split. The slots keep their size, so the compiled gradient is
reused: a round costs the adversary's rollouts and no compile after the first.

Each round draws its starts from a stream of its own (``stream``), so the rounds search
different corners of the envelope, and a slot's noise key is that of its start: the slots'
rows (with their stream) are the whole state of the alternation, kept in the checkpoint.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd

from hexajax import ensemble, sharding
from hexajax.fields import declared
from tuning import adversary
from tuning.certify import annotate
from tuning.search import MAX_ITERATIONS

ROUND_STRIDE = 1_000  # round r's starts: adversary stream + (r + 1) × this (starts ≤ this)


@dataclasses.dataclass(frozen=True)
class Alternation:
    """``[adversarial]`` of a tune config (``members`` 0: off), declared (hexajax.fields)."""

    members: int = declared(0, 0, ROUND_STRIDE, doc="adversarial training slots (0: off)")
    every: int = declared(20, 1, MAX_ITERATIONS, doc="optimiser steps between rounds")
    starts: int = declared(32, 1, ROUND_STRIDE, doc="the adversary's vmapped ascents per round")
    steps: int = declared(4, 0, 100, doc="gradient steps per ascent")

    @property
    def on(self) -> bool:
        return self.members > 0

    def budget(self) -> adversary.Budget:
        return adversary.Budget(starts=self.starts, steps=self.steps)


def stream(round_index: int) -> int:
    return adversary.ADVERSARY_STREAM + (round_index + 1) * ROUND_STRIDE


def worst_cases(found: pd.DataFrame, k: int) -> pd.DataFrame:
    """The ``k`` worst controllable rows of an adversary's answer (crashes first, then cost),
    the worst repeated if fewer than ``k`` are controllable; None if none is."""
    ok = found[found["feasible"]].sort_values(["crashed", "cost"], ascending=False)
    if not len(ok):
        return None
    picks = [i % len(ok) for i in range(k)]
    return ok.iloc[picks].reset_index(drop=True)


def search_round(
    controller,
    vehicle,
    env,
    flight,
    alt: Alternation,
    seed: int,
    round_index: int,
    weights,
    adjust=None,
) -> pd.DataFrame | None:
    """The slots' rows of one round (ensemble AXES + ``stream``, ``cost``, ``crashed``)."""
    s = stream(round_index)
    found = adversary.search(
        controller,
        vehicle,
        env,
        flight,
        alt.budget(),
        seed,
        weights=weights,
        adjust=adjust,
        stream=s,
    )
    worst = worst_cases(annotate(found, vehicle), alt.members)
    if worst is None:
        return None
    return worst[list(ensemble.AXES) + ["cost", "crashed"]].assign(stream=s)


def training_ensemble(
    base: ensemble.Ensemble, slots: pd.DataFrame, flight, vehicle, env, seed: int
) -> ensemble.Ensemble:
    """The training split's draws followed by the adversarial slots, stacked alike whatever
    fault sets the slots hold (fault entries and sensing from the envelope)."""
    adv_rows = slots[list(ensemble.AXES)].copy()
    adv_rows.insert(0, "split", "adversarial")
    keys = np.concatenate(
        [ensemble.keys(seed, [r], int(s)) for r, s in zip(slots["seed"], slots["stream"])]
    )
    rows = pd.concat([base.rows, adv_rows], ignore_index=True)
    sensing = ensemble.uses_sensors(env.sensors)
    ens = ensemble.build(
        dataclasses.replace(flight, sensing=sensing),
        vehicle,
        rows,
        np.concatenate([sharding.gather(base.keys), keys]),
        fault_sets=env.faults,
    )
    return ensemble.sharded(ens, "the training split with its adversarial slots")
