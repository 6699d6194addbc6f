"""A tuning run: build the splits, search, checkpoint, select on validation, evaluate, report.

The gains returned are those with the lowest validation cost among the points evaluated on
validation (the start included: if nothing beats the starting gains, they are returned).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import shutil
import sys
from pathlib import Path

import jax
import numpy as np
import pandas as pd

from hexajax import interrupt, rundir
from hexajax.ensemble import sharded
from hexajax.errors import ConfigError, OutputError
from hexajax.io import write_text
from hexajax.userfiles import load_json
from hexajax.vehicle import VehicleParams
from tuning import checkpoint, chunks, detector, driver, minmax
from tuning.config import TuneConfig
from tuning.driver import TuneInterrupted
from tuning.ensemble import SPLITS, build
from tuning.objective import Objective
from tuning.params import GainSpace
from tuning.search import CMAESMethod, GradientMethod, Method, RandomMethod, make_optimizer

CHECKPOINT_DIR = "checkpoint"


@dataclasses.dataclass(frozen=True)
class Problem:
    cfg: TuneConfig
    vehicle: VehicleParams
    space: GainSpace
    ensembles: dict  # split -> Ensemble
    objectives: dict  # split -> Objective
    z0: dict


def setup(cfg, vehicle: VehicleParams | None = None) -> Problem:
    """The splits' ensembles and objectives of ``cfg`` on its vehicle (``vehicle`` overrides)."""
    vehicle = vehicle or cfg.vehicle
    space = GainSpace.for_controller(cfg.controller, vehicle, cfg.free, cfg.flight.dt)
    ensembles = {
        s: sharded(build(cfg.splits[s], cfg.flight, vehicle, cfg.seed, s), f"the {s} split")
        for s in SPLITS
    }
    opt = cfg.optimizer
    largest = max(max(e.size for e in ensembles.values()), cfg.certify_members)
    chunk = chunks.size_for(ensembles["train"].size, largest)  # one compiled flight (chunks.py)
    objectives = {
        s: Objective(
            space,
            cfg.controller,
            vehicle,
            e,
            cfg.weights,
            smoothing=opt.smoothing if s == "train" else 0.0,
            remat=opt.remat,
            per_member=per_member_gains(e.size),
            chunk=chunk,
        )
        for s, e in ensembles.items()
    }
    z0 = space.from_gains(cfg.start, cfg.sensor_start)
    return Problem(cfg, vehicle, space, ensembles, objectives, z0)


# Per-member gain copies (tuning.objective._mean_cost) pay off once the members are sharded or
# many: measured side by side (experiments/benchmarks/ensemble_size.py, docs/robust_tuning.md),
# a reverse-mode step was ×0.66 the shared-gains time at 64 members on 2 devices and ×0.62 at
# 1,024 on one, but ×1.17–1.36 at 20–64 members on one device.
PER_MEMBER_MIN = 256


def per_member_gains(members: int) -> bool:
    """Whether members fly their own copies of the gains (see PER_MEMBER_MIN)."""
    from hexajax import sharding

    return sharding.member_devices() > 1 or members >= PER_MEMBER_MIN


def make_method(problem: Problem) -> Method:
    cfg, space = problem.cfg, problem.objectives["train"].space
    if cfg.method == "adam":
        o = cfg.optimizer
        return GradientMethod(
            space, make_optimizer(o.name, o.learning_rate, o.clip_norm, o.iterations)
        )
    cma = CMAESMethod(space, cfg.cmaes_sigma0, cfg.cmaes_popsize)
    return cma if cfg.method == "cmaes" else RandomMethod(space, cma.strategy.lam)


def evaluator(method: Method, objective, gradient_mode: str):
    """What ``method.step`` is given to evaluate on ``objective``: its cost and gradient at z
    (``gradient_mode``: forward, reverse or auto), or the costs of a population."""
    if method.evaluates == "gradient":
        return lambda z: objective.value_and_grad(z, gradient_mode)
    return objective.population


def n_steps(problem: Problem, method) -> int:
    """Steps that spend (at most) the gradient run's rollout budget: iterations × members."""
    members = problem.ensembles["train"].size
    budget = problem.cfg.optimizer.iterations * members
    return max(1, budget // method.rollouts_per_step(members))


def eval_interval(problem: Problem, method) -> int:
    """Steps between validations: ``optimizer.eval_every`` gradient steps' worth of rollouts."""
    members = problem.ensembles["train"].size
    per_step = method.rollouts_per_step(members)
    return max(1, problem.cfg.optimizer.eval_every * members // per_step)


def _fingerprint(cfg) -> str:
    return json.dumps(cfg.raw, sort_keys=True)


def search(
    problem: Problem,
    out: Path,
    resume: bool = False,
    progress: bool = True,
    stop_after: int | None = None,
    announce=None,
    wall_budget_s: float | None = None,
) -> tuple[dict, dict]:
    """Run (or continue) the search; returns (state, meta) with ``state["selected_z"]`` the
    validation-selected point and ``meta["history"]`` one row per step.

    ``stop_after``: return after this many steps in this call (for tests of resume);
    ``announce()`` is called once everything is checked, before the first compile;
    ``wall_budget_s``: also stop once the search has run this long after its first step (which
    holds the compile) — equal-wall-time comparisons of methods."""
    cfg, space = problem.cfg, problem.space
    method = make_method(problem)
    alternation = _Alternation(problem) if cfg.adversarial.on else None
    train = problem.objectives["train"]
    z0 = space.flatten(problem.z0)
    state = dict(search=method.init(z0, jax.random.PRNGKey(cfg.seed)), selected_z=z0)
    ckpt = Path(out) / CHECKPOINT_DIR
    val = problem.objectives["validation"]
    if resume:
        saved, meta = checkpoint.load(ckpt, state)
        if meta["fingerprint"] != _fingerprint(cfg):
            raise _other_config(ckpt)
        state = saved
        if alternation:
            alternation.restore(meta)
    if announce:
        announce()
    if not resume:
        _say(
            f"evaluating the starting gains on the validation split ({val.ensemble.size} "
            "members; compiling)..."
        )
        val0 = val.cost(problem.z0)
        meta = dict(
            step=0,
            rollouts=0,
            wall_s=0.0,
            best_val=val0,
            history=[],
            fingerprint=_fingerprint(cfg),
            method=method.name,
        )
        meta["history"].append(
            dict(step=0, rollouts=0, train_cost=None, val_cost=val0, grad_norm=None, wall_s=0.0)
        )
        if alternation:
            meta = alternation.round(meta, np.asarray(z0), 0, 0)
    total = n_steps(problem, method)

    if not resume:  # step 0: from here on an interrupted run can be resumed
        checkpoint.save(ckpt, state, meta)

    def objective():  # this round's training objective (with its adversarial slots)
        return alternation.objective if alternation else train

    if meta["step"] < total:  # the bar stands at its first step until this is done
        what = "gradient" if method.evaluates == "gradient" else "population step"
        _say(f"compiling the training {what} ({objective().ensemble.size} members)...")

    def after_step(step, search_state, meta):
        if alternation and step % cfg.adversarial.every == 0 and step < total:
            index = step // cfg.adversarial.every
            return alternation.round(meta, np.asarray(method.current(search_state)), index, step)
        return meta

    mode = cfg.optimizer.gradient
    loop = driver.Search(
        step=lambda s: method.step(s, evaluator(method, objective(), mode)),
        current=method.current,
        validate=lambda current: val.cost(space.unflatten(current)),
        total=total,
        rollouts_per_step=lambda: method.rollouts_per_step(objective().ensemble.size),
        eval_every=eval_interval(problem, method),
        checkpoint_every=cfg.optimizer.checkpoint_every,
        desc=f"tune ({method.name})",
        after_step=after_step,
    )
    return driver.run(
        loop,
        ckpt,
        state,
        meta,
        progress=progress,
        stop_after=stop_after,
        wall_budget_s=wall_budget_s,
    )


def _say(message: str) -> None:
    """One line on stderr naming the long phase that starts (compiles show no progress)."""
    print(f"hexajax tune: {message}", file=sys.stderr, flush=True)


class _Alternation:
    """The min–max rounds of a search (tuning/minmax.py): each replaces the training
    objective's adversarial slots; the slots' rows live in ``meta["adversarial"]``."""

    def __init__(self, problem: Problem):
        self.problem = problem
        self.base = self.objective = problem.objectives["train"]
        assert problem.cfg.envelope is not None  # min-max rounds need an envelope (config.py)
        self.env = problem.cfg.envelope.envelope
        from hexajax import sharding

        size, devices = (
            self.base.ensemble.size + problem.cfg.adversarial.members,
            (sharding.member_devices()),
        )
        if size % devices:
            raise ConfigError(
                f"adversarial.members: the training split with its slots has "
                f"{size} members, which do not split evenly over {devices} "
                f"devices; use a multiple of {devices}"
            )

    def _install(self, slots):
        p = self.problem
        ens = minmax.training_ensemble(
            p.ensembles["train"], slots, p.cfg.flight.shared(), p.vehicle, self.env, p.cfg.seed
        )
        self.objective = dataclasses.replace(self.base, ensemble=ens)

    def restore(self, meta: dict):
        self._install(pd.DataFrame(meta["adversarial"]["slots"]))

    def round(self, meta: dict, z_flat, index: int, step: int) -> dict:
        """Search the current gains' worst cases and install them; the new meta."""
        p, space = self.problem, self.problem.space
        z = space.unflatten(np.asarray(z_flat))
        slots = minmax.search_round(
            self.base.controller_for(z),
            p.vehicle,
            self.env,
            p.cfg.flight.shared(),
            p.cfg.adversarial,
            p.cfg.seed,
            index,
            p.cfg.weights,
            adjust=functools.partial(space.with_sensors, z),
        )
        if slots is None:  # nothing controllable found: keep the slots of the last round
            if "adversarial" not in meta:
                raise OutputError("adversarial: the envelope has no controllable fault set")
            return meta
        self._install(slots)
        record = dict(
            round=index,
            step=step,
            crashes=int(slots["crashed"].sum()),
            worst_cost=float(slots["cost"].max()),
        )
        print(
            f"hexajax tune: adversarial round {index} at step {step}: {record['crashes']} "
            f"crash(es) among the {len(slots)} worst cases, worst cost "
            f"{record['worst_cost']:.1f} deg^2 s",
            file=sys.stderr,
            flush=True,
        )
        rounds = meta.get("adversarial", {}).get("rounds", []) + [record]
        slots_json = json.loads(slots.to_json(orient="records"))
        return dict(meta, adversarial=dict(slots=slots_json, rounds=rounds))


def prepare_output(out: Path, resume: bool, force: bool, create: bool = True, inputs=()) -> bool:
    """Check (resume) or create ``out`` (``create``: False only checks); True if created.
    ``inputs``: files the run reads, which ``--force`` must not delete."""
    out = rundir.check_out(out, force=force, resume=resume, resumable=True, inputs=inputs)
    if resume:
        checkpoint.require(out / CHECKPOINT_DIR)
        return False
    if create:
        rundir.fresh(out, force, command="tune")
    return create


def _other_config(ckpt: Path) -> OutputError:
    return OutputError(
        f"--resume: the checkpoint in {ckpt} was written with a different config "
        "(preset, method, seed or file)"
    )


def finished(out: Path, fingerprint: str, keys: tuple[str, ...]) -> dict | None:
    """The summary of the finished run in ``out`` (summary.json, written last; it must hold
    ``keys``), None if the run is not finished; one OutputError if its checkpoint was another
    config's, as a resume of an unfinished run would say."""
    out = Path(out)
    if not (out / "summary.json").exists():
        return None
    meta = load_json(out / CHECKPOINT_DIR / checkpoint.META, "--resume")
    if meta.get("fingerprint") != fingerprint:
        raise _other_config(out / CHECKPOINT_DIR)
    summary = load_json(out / "summary.json", "--resume")
    missing = [k for k in keys if k not in summary]
    if missing:
        raise OutputError(
            f"--resume: {out}/summary.json lacks {', '.join(missing)} (another hexajax "
            "version's, or edited); --force redoes the run"
        )
    print(
        f"--resume: {out} is finished (summary.json); nothing to resume, its results below "
        "(--force redoes it)",
        file=sys.stderr,
    )
    return summary


# What the command line prints of a tune's summary.json.
SUMMARY_KEYS = ("baseline", "tuned", "rollouts", "wall_s", "verdict", "certificate")


def run_job(out, resume: bool, force: bool, start, finish, fingerprint: str, keys) -> dict:
    """The skeleton of a tuning job (``tune`` and ``tune --batch``): ``start()`` writes the
    inputs and searches, returning (state, meta); ``finish(state, meta)`` writes the outputs.
    A resume of a finished run returns its summary (``finished``: ``fingerprint`` and ``keys``).

    Interrupted before its first checkpoint, the job leaves nothing behind (``out`` is removed
    if this call created it); after it, ``TuneInterrupted`` says where to resume."""
    out = Path(out)
    with rundir.claim(out):  # before --force deletes anything: a run in use is never replaced
        created = prepare_output(out, resume, force)
        if resume and (summary := finished(out, fingerprint, keys)) is not None:
            return summary
        try:
            state, meta = start()
        except KeyboardInterrupt:
            if created and not checkpoint.exists(out / CHECKPOINT_DIR):
                shutil.rmtree(out, ignore_errors=True)
            raise
        try:
            interrupt.check()
            return finish(state, meta)
        except KeyboardInterrupt as e:
            raise TuneInterrupted(
                str(out / CHECKPOINT_DIR), interrupt.signum_of(e), done="the search is complete"
            ) from None


def tune(
    cfg,
    out,
    resume: bool = False,
    force: bool = False,
    progress: bool = True,
    vehicle: VehicleParams | None = None,
    announce=None,
    wall_budget_s: float | None = None,
) -> dict:
    """Run a whole tuning job into ``out``; returns the summary (also in summary.json).

    Several processes (``jax.distributed``) run one job together, each with the same ``cfg``:
    the members are sharded over every device, the search runs in lockstep, and only process 0
    writes ``out``; the others run the same job quietly into a scratch directory (removed at the
    end), so that every collective call happens in every process. A resume needs ``out``
    visible to every process: the others start from process 0's checkpoint."""
    import jax

    if jax.process_index() == 0:
        return _tune(cfg, Path(out), resume, force, progress, vehicle, announce, wall_budget_s)
    import contextlib
    import os
    import tempfile

    with (
        tempfile.TemporaryDirectory(prefix="hexajax-tune-peer-") as scratch,
        open(os.devnull, "w") as quiet,
        contextlib.redirect_stderr(quiet),
        contextlib.redirect_stdout(quiet),
    ):
        private = Path(scratch) / "run"
        # A finished run: every process returns, as process 0 does (none enters the search).
        if resume and (summary := finished(Path(out), _fingerprint(cfg), SUMMARY_KEYS)):
            return summary
        if resume:
            rundir.fresh(private, command="tune")
            shutil.copytree(Path(out) / CHECKPOINT_DIR, private / CHECKPOINT_DIR)
        return _tune(cfg, private, resume, False, False, vehicle, None, wall_budget_s)


def _tune(cfg, out: Path, resume, force, progress, vehicle, announce, wall_budget_s) -> dict:
    from tuning.report import write_outputs

    problem = None

    def start():
        nonlocal problem
        if not resume:
            write_text(json.dumps(cfg.raw, indent=2) + "\n", out / "config.json")
        problem = setup(cfg, vehicle)
        return search(
            problem,
            out,
            resume=resume,
            progress=progress,
            announce=announce,
            wall_budget_s=wall_budget_s,
        )

    def finish(state, meta):
        wide, state, meta = detector.extend(problem, state, meta, out / CHECKPOINT_DIR, progress)
        return write_outputs(out, wide, state, meta)

    return run_job(
        out,
        resume,
        force,
        start,
        finish,
        _fingerprint(cfg),
        SUMMARY_KEYS,
    )
