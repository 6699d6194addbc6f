"""The one search loop of every tune (``tune``, its min–max rounds, and ``tune --batch``): it
owns the step count, validation selection, the history, checkpoints, the progress bar and
interrupts. What a step does is the caller's ``Search``: a method's step on one problem
(tuning/run.py) or one vmapped step of every variant (tuning/batch.py).

State is ``{"search": the method's state pytree, "selected_z": the validation-selected
point(s)}`` (arrays) and JSON (``meta``); ``committed`` is replaced in one store per step, so
Ctrl-C always finds a consistent pair to checkpoint. The randomness is the state's own PRNG key:
a resumed run repeats an uninterrupted one bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np

from hexajax import interrupt
from tuning import checkpoint


class TuneInterrupted(Exception):
    """Raised after Ctrl-C or SIGTERM, once the checkpoint is on disk (``done``: what of the
    job was complete, said to the user; empty inside the search)."""

    def __init__(self, checkpoint_dir: str, signum: int = 2, done: str = ""):
        super().__init__(checkpoint_dir)
        self.signum, self.done = signum, done


@dataclasses.dataclass
class Search:
    """One search, as the loop drives it.

    ``step(search) -> (search, info)``: one step of the method's state (``info``: ``train_cost``
    and ``grad_norm``, numbers or one per variant); ``current(search)``: the point(s) to
    validate; ``validate(current)``: their validation cost(s); ``after_step(step, search,
    meta)``: the new meta (a min–max round), or None.
    """

    step: Callable[[Any], tuple[Any, dict]]
    current: Callable[[Any], Any]
    validate: Callable[[np.ndarray], Any]
    total: int  # steps of the whole search
    rollouts_per_step: Callable[[], int]
    eval_every: int
    checkpoint_every: int
    desc: str  # the progress bar's
    after_step: Callable[[int, Any, dict], dict] | None = None


def select(best, selected: np.ndarray, cost, current: np.ndarray):
    """(best cost(s), selected point(s)) after validating ``current`` at ``cost``: a point is kept
    where its cost is lower than the best so far (one point, or one per variant: rows)."""
    cost, best_arr = np.asarray(cost, dtype=float), np.asarray(best, dtype=float)
    better = cost < best_arr
    if better.ndim:  # one point per variant (rows)
        selected = np.where(better[:, None], current, selected)
    elif better:
        selected = np.array(current)
    return np.where(better, cost, best_arr).tolist(), selected


def _number_or_list(x, nan_is_none: bool = False):
    """A history entry: a number, or a list of one per variant (None stays None)."""
    if x is None:
        return None
    a = np.asarray(x, dtype=float)
    if a.ndim:
        return a.tolist()
    return None if nan_is_none and math.isnan(float(a)) else float(a)


def run(
    search: Search,
    ckpt: Path,
    state: dict,
    meta: dict,
    *,
    progress: bool = True,
    stop_after: int | None = None,
    wall_budget_s: float | None = None,
) -> tuple[dict, dict]:
    """Drive ``search`` from (``state``, ``meta``) to its last step (or ``stop_after`` steps in
    this call, or ``wall_budget_s`` seconds after its first step); (state, meta) at the end."""
    from tqdm.auto import tqdm

    def save(committed):
        checkpoint.save(ckpt, *committed)

    committed = (state, meta)
    bar = tqdm(
        total=search.total,
        initial=meta["step"],
        desc=search.desc,
        disable=not progress,
        unit="step",
        dynamic_ncols=True,
    )
    done_here = 0
    try:
        while (
            committed[1]["step"] < search.total
            and (stop_after is None or done_here < stop_after)
            and not _over(committed[1], wall_budget_s)
        ):
            interrupt.check()
            state, meta = dict(committed[0]), dict(committed[1])
            start = time.perf_counter()
            state["search"], info = search.step(state["search"])
            # JAX dispatches asynchronously: wait for the step's device work here, so that its
            # time is the step's (the wait used to fall after the clock, in no step's wall_s:
            # the PX4 example reported 228 s for 100 generations that took 6 min 47 s).
            jax.block_until_ready((state["search"], info))
            step = meta["step"] + 1
            rollouts = meta["rollouts"] + search.rollouts_per_step()
            if search.after_step is not None:
                meta = search.after_step(step, state["search"], meta)
            val_cost = None
            if step % search.eval_every == 0 or step == search.total:
                current = np.asarray(search.current(state["search"]))
                val_cost = search.validate(current)
                meta["best_val"], state["selected_z"] = select(
                    meta["best_val"], state["selected_z"], val_cost, current
                )
            wall = meta["wall_s"] + time.perf_counter() - start
            row = dict(
                step=step,
                rollouts=rollouts,
                train_cost=_number_or_list(info["train_cost"]),
                val_cost=_number_or_list(val_cost),
                grad_norm=_number_or_list(info["grad_norm"], nan_is_none=True),  # populations
                wall_s=round(wall, 3),
            )
            meta.update(step=step, rollouts=rollouts, wall_s=wall, history=meta["history"] + [row])
            committed = (state, meta)
            done_here += 1
            bar.update(1)
            train = np.mean(info["train_cost"])
            bar.set_postfix(train=f"{train:.4g}", best_val=f"{np.mean(meta['best_val']):.4g}")
            if step % search.checkpoint_every == 0:
                save(committed)
    except KeyboardInterrupt as e:
        save(committed)
        raise TuneInterrupted(str(ckpt), interrupt.signum_of(e)) from None
    finally:
        bar.close()
    save(committed)
    return committed[0], committed[1]


def _over(meta: dict, budget: float | None) -> bool:
    """The search has spent ``budget`` seconds after its first step."""
    h = meta["history"]
    return budget is not None and len(h) > 1 and meta["wall_s"] - h[1]["wall_s"] >= budget
