"""The detector stage of a tune: the fault detector's gains (``outer.fdi.*``) searched for the
attitude gains the tune selected, over the tune's own training members.

A ``+fdi`` controller switches a rotor off when its moment residual says it failed
(hexajax/control/fdi.py). Its defaults were chosen on the default vehicle and envelope
(docs/robust_tuning.md, "The detector over the envelope"); on another vehicle they isolate
healthy rotors. The latch has no gradient, so the attitude search cannot move these gains:
after it, CMA-ES (tuning/cmaes.py) searches them in the bounded log-coordinates of the tuning
gain space, the attitude gains fixed. Each candidate flies the whole training split. The best
one is kept only if it also beats the start on members it was not chosen on (the tune's own
rule: the start is returned where nothing beats it), with no more false isolations there. In
an envelope tune these are as many fresh draws of the envelope as the training split has, and
its corners where it flies them (the same extremes, where false isolations concentrate, with
noise of their own): a false isolation is rare, and the validation split's 16 members cannot
see a rate of 0.01. They share the training split's compiled evaluation where their fault sets
have its widths (always with the corners). In a tune of Cartesian splits, the validation split.

Score of a detector on a split (lower is better), per flight:

    100 × healthy rotors isolated per flight   (a false isolation; the certificate's bound)
  + 100 × share of flights crashed
  +  20 × share of flights with a dead or reversed rotor (F1, F4) left working
  +   1 × mean isolation delay of those rotors [s]  (5 s where none is found)
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from hexajax import interrupt
from hexajax.control.loop import features_of
from hexajax.fault_sets import FaultSet
from hexajax.fields import declared
from tuning.cmaes import CMAES, popsize_field
from tuning.driver import TuneInterrupted
from tuning.params import GainSpace

FDI_FREE = (
    "outer.fdi.threshold",
    "outer.fdi.persistence",
    "outer.fdi.bandwidth",
    "outer.fdi.isolation",
    "outer.fdi.holdoff",
)
WEIGHTS = {"false_per_flight": 100.0, "crash_share": 100.0, "missed_share": 20.0, "delay_s": 1.0}
NOT_FOUND_DELAY_S = 5.0  # the delay charged where no dead rotor is isolated at all
INTERRUPTED_STAGE = (
    "the attitude search is complete, the detector stage is not (--resume searches it again)"
)
SELECTION_STREAM = 5_000_011  # noise keys of the selection draws: no split, certification or
# adversary shares them (tests/test_tuning.py checks the streams apart)


@dataclasses.dataclass(frozen=True)
class DetectorSearch:
    """``[detector]`` of a tune config: the detector stage (tuning/detector.py) of a ``+fdi``
    tune, over the ``outer.fdi.*`` gains its ``free`` list does not name."""

    generations: int = declared(
        6, 0, 1000, doc="CMA-ES generations over outer.fdi.* after the attitude search (0: off)"
    )
    popsize: int = popsize_field(256, "candidates per generation (0: CMA-ES's default)")
    sigma0: float = declared(0.5, 0.0, 5.0, "in z units", "initial step size", lo_open=True)


def remaining(free) -> tuple[str, ...]:
    """The detector gains the stage searches: those the attitude search did not tune."""
    return tuple(n for n in FDI_FREE if n not in free)


def applies(controller, free, settings: DetectorSearch) -> bool:
    """Whether a tune of ``controller`` with ``free`` gains runs the detector stage."""
    return features_of(controller).fdi and bool(remaining(free)) and settings.generations > 0


def record(metrics, faults, n_rotors: int) -> dict:
    """The detector's record over one split's members (module docstring), with its score;
    ``faults``: each member's fault set, whose dead (F1) or reversed (F4) rotors a detector
    must isolate (``metrics.fdi_missed`` counts those)."""
    dead = np.array([bool({"F1", "F4"} & set(FaultSet.parse(f, n_rotors).kinds)) for f in faults])
    delay = np.asarray(metrics.fdi_delay_s, dtype=float)[dead]
    found = delay[np.isfinite(delay)]
    out = dict(
        false_per_flight=float(np.mean(metrics.fdi_false_alarms)),
        crash_share=float(np.mean(metrics.crashed)),
        missed_share=float(np.mean(np.asarray(metrics.fdi_missed)[dead] > 0))
        if dead.any()
        else 0.0,
        delay_s=float(found.mean()) if found.size else (NOT_FOUND_DELAY_S if dead.any() else 0.0),
    )
    out["score"] = sum(w * out[k] for k, w in WEIGHTS.items())
    return out


@dataclasses.dataclass(frozen=True)
class Stage:
    """The detector stage over a tune's objectives on the widened gain space (attitude, sensor
    and detector gains): ``z`` holds the selected attitude and sensor gains, the candidates
    ``x`` the detector's (``space``). Each candidate flies a split through its objective's
    compiled evaluation, which the tune's final evaluation then reuses."""

    objectives: dict  # split -> Objective on the widened space
    space: GainSpace  # the detector's gains alone
    z: dict  # the widened space's z without the detector's gains

    def judge(self, x, split: str) -> dict:
        objective = self.objectives[split]
        _, _, metrics = objective.evaluate({**self.z, **self.space.unflatten(jnp.asarray(x))})
        rows = objective.ensemble.rows["faults"]
        return record(metrics, list(rows), objective.vehicle.n_rotors)

    def search(self, settings: DetectorSearch, seed: int, progress: bool = True) -> dict:
        """CMA-ES from the controller's detector gains; the stage's record (JSON): the start's
        and the best candidate's records on both splits, which was kept, and its ``z``."""
        from tqdm.auto import tqdm

        start = time.perf_counter()
        base = self.objectives["train"].controller.gains
        x0 = np.asarray(self.space.flatten(self.space.from_gains(base)))
        strategy = CMAES(self.space.size, settings.popsize)
        state, key = strategy.init(jnp.asarray(x0), settings.sigma0), jax.random.PRNGKey(seed)
        best_x, best = x0, self.judge(x0, "train")
        first = best
        total = settings.generations * strategy.lam
        with tqdm(
            total=total, desc="detector (cmaes)", disable=not progress, unit="flight set"
        ) as bar:
            for g in range(settings.generations):
                xs = np.asarray(strategy.ask(state, jax.random.fold_in(key, g)))
                scores = []
                for x in xs:
                    interrupt.check()  # Ctrl-C stops here: a resume searches again
                    r = self.judge(x, "train")
                    scores.append(r["score"] if math.isfinite(r["score"]) else np.inf)
                    if r["score"] < best["score"]:
                        best_x, best = x.copy(), r
                    bar.update(1)
                    bar.set_postfix(best=f"{best['score']:.4g}")
                state = strategy.tell(state, jnp.asarray(xs), jnp.asarray(scores))
        val_start, val_best = self.judge(x0, "selection"), self.judge(best_x, "selection")
        kept = "searched" if better(val_best, val_start) else "start"
        x = best_x if kept == "searched" else x0
        values = self.space.values(self.space.unflatten(jnp.asarray(x)))
        return dict(
            kept=kept,
            z=[float(v) for v in x],
            gains={n.split(".")[-1]: round(float(v[0]), 6) for n, v in values.items()},
            selection=self.objectives["selection"].ensemble.size,
            start=dict(train=first, selection=val_start),
            searched=dict(train=best, selection=val_best),
            train_evaluations=total + 1,  # each a flight of the whole training split
            wall_s=round(time.perf_counter() - start, 2),
        )


def better(searched: dict, start: dict) -> bool:
    """Whether the searched detector's record on the selection draws beats the start's: a lower
    score and no more false isolations (a shorter delay never buys a healthy rotor)."""
    fewer = searched["false_per_flight"] <= start["false_per_flight"]
    return fewer and searched["score"] < start["score"]


def say(stage: dict) -> None:
    """One line on stderr: what the stage kept and why."""
    s, b = stage["start"]["selection"], stage["searched"]["selection"]
    what = "kept the searched gains" if stage["kept"] == "searched" else "kept the start gains"
    print(
        f"hexajax tune: detector stage {what}: selection score {s['score']:.3g} → "
        f"{b['score']:.3g}, false isolations per flight {s['false_per_flight']:.3f} → "
        f"{b['false_per_flight']:.3f}",
        file=sys.stderr,
        flush=True,
    )


def extend(problem, state: dict, meta: dict, ckpt, progress: bool = True):
    """(problem, state, meta) with the detector stage done: the problem's gain space widened by
    ``outer.fdi.*`` so that every output (gains.json, the certificate, REPORT.md) flies and names
    the kept detector gains, and the stage's record in ``meta["detector"]`` (checkpointed: a
    resumed run does not search again). Unchanged where the stage does not apply."""
    from tuning import checkpoint

    cfg = problem.cfg
    if not applies(cfg.controller, cfg.free, cfg.detector):
        return problem, state, meta
    dt, names = problem.cfg.flight.dt, remaining(cfg.free)
    z = problem.space.unflatten(jnp.asarray(state["selected_z"]))
    fdi = GainSpace.for_controller(cfg.controller, problem.vehicle, names, dt)
    wide = GainSpace.for_controller(cfg.controller, problem.vehicle, cfg.free + names, dt)
    problem = dataclasses.replace(
        problem,
        space=wide,
        objectives={s: dataclasses.replace(o, space=wide) for s, o in problem.objectives.items()},
        z0=wide.from_gains(cfg.start, cfg.sensor_start),
    )
    if "detector" not in meta:
        print(
            f"hexajax tune: detector stage: CMA-ES over {', '.join(names)} with the tuned "
            f"attitude gains ({problem.ensembles['train'].size} training members; compiling)...",
            file=sys.stderr,
            flush=True,
        )
        objectives = dict(train=problem.objectives["train"], selection=selection(problem))
        stage = Stage(objectives, fdi, z)
        try:
            found = stage.search(cfg.detector, cfg.seed, progress)
        except KeyboardInterrupt as e:  # the search's checkpoint stands; the stage's does not
            raise TuneInterrupted(
                str(ckpt), interrupt.signum_of(e), done=INTERRUPTED_STAGE
            ) from None
        meta = dict(meta, detector=found)
        checkpoint.save(ckpt, state, meta)
        say(meta["detector"])
    z_wide = {**z, **fdi.unflatten(jnp.asarray(meta["detector"]["z"]))}
    return problem, dict(state, selected_z=np.asarray(wide.flatten(z_wide))), meta


def selection(problem):
    """The objective a searched detector must beat the start on (module docstring)."""
    from hexajax.ensemble import sharded
    from tuning import envelope

    cfg = problem.cfg
    if cfg.envelope is None:
        return problem.objectives["validation"]
    train, spec = problem.objectives["train"], cfg.envelope
    rows = envelope.draw(spec.envelope, spec.count("train"), cfg.seed, SELECTION_STREAM)
    if spec.with_corners("train"):  # where false isolations concentrate (docs/robust_tuning.md)
        rows = pd.concat([rows, envelope.corners(spec.envelope)], ignore_index=True)
        rows["seed"] = np.arange(len(rows))
    flight = cfg.flight.shared()
    ens = envelope.build(flight, problem.vehicle, rows, cfg.seed, SELECTION_STREAM, "selection")
    return dataclasses.replace(train, ensemble=sharded(ens, "the detector's selection draws"))
