"""Batch tuning: every variant of a ``--batch`` file tuned in one vmapped optimiser run.

Each variant k is the tuning job ``tune(cfg on vehicle k)`` — its own ensembles (the same
members and noise keys on its vehicle), its own starting gains (the paper's for that vehicle),
its own search state (adam's, or CMA-ES's distribution and PRNG key) and its own validation
selection. One compiled step is the single tune's ``method.step`` vmapped over the variants
(tuning/search.py; of the per-member vmap inside the objective), so a batch equals K separate
runs with the same seed (tested) at the cost of one compile. Every method runs in a batch;
gradient descent takes reverse-mode gradients (a single run's ``gradient = "auto"`` takes
forward mode for ≤ 3 scalars: the same gradient to rounding).

Outputs: ``gains.parquet`` (one row per variant: its fields, the tuned gains, start and tuned
cost per split, test crashes), ``gains/NAME.json`` (fly a variant's gains with ``--gains``),
``history.csv``, ``gains_vs_field.png`` and ``REPORT.md``.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from hexajax import interrupt, io, plotting
from hexajax.errors import ConfigError, OutputError
from hexajax.rollout import stack
from tuning import checkpoint, detector, driver, params, variants
from tuning.config import TuneConfig
from tuning.ensemble import SPLITS
from tuning.objective import _mean_cost, _population, _reverse
from tuning.report import gains_document
from tuning.run import CHECKPOINT_DIR, eval_interval, make_method, n_steps, run_job, setup

plt = plotting.plt
MAX_VARIANT_STEPS = 100_000  # variants × iterations: the history in meta.json stays < 16 MiB
BATCH_FILE = "batch.json"  # the variants as given (types kept), read back by --resume


@dataclasses.dataclass(frozen=True)
class Batch:
    cfg: TuneConfig  # the job's config (its vehicle: the base the variants' fields replace)
    rows: pd.DataFrame  # the variants as given
    problems: list  # tuning.run.Problem per variant
    space: params.GainSpace
    args: dict  # split -> (controllers, vehicles, scenarios, keys), stacked over variants
    z0: np.ndarray  # (K, P)

    @property
    def size(self) -> int:
        return len(self.problems)


def configs(cfg, vehicles, names=None) -> list:
    """The tuning config of each variant: ``cfg`` on that vehicle (validated, as a single run;
    an error names the variant); refuses what a batch cannot run before anything compiles."""
    from tuning import config as tune_config

    if cfg.method == "adam" and cfg.optimizer.gradient == "forward":
        raise ConfigError(
            "optimizer.gradient: a batch takes reverse-mode gradients (one "
            'compiled step for every variant); use "auto" or "reverse"'
        )
    steps = len(vehicles) * cfg.optimizer.iterations
    if steps > MAX_VARIANT_STEPS:
        raise ConfigError(
            f"--batch: {len(vehicles)} variants × {cfg.optimizer.iterations} "
            f"iterations; at most {MAX_VARIANT_STEPS:,} variant-steps per job "
            "(the checkpoint keeps every step's costs)"
        )
    cfgs = []
    for i, v in enumerate(vehicles):
        try:
            cfgs.append(tune_config.build(cfg.raw, vehicle=v))
        except ConfigError as e:
            name = f" ({names[i]})" if names is not None else ""
            raise ConfigError(f"--batch: row {i + 1}{name}: {e}") from None
    tune_config.check_memory(cfgs[0], variants=len(cfgs))
    if detector.applies(cfg.controller, cfg.free, cfg.detector):
        print(
            "hexajax tune --batch: note: a batch runs no detector stage; each variant keeps the "
            "outer.fdi.* gains free does not name (tune one variant alone to search them)",
            file=sys.stderr,
            flush=True,
        )
    return cfgs


def build(cfg, rows: pd.DataFrame, vehicles, cfgs=None) -> Batch:
    """The batch of ``cfg`` over the variants' ``vehicles`` (rows as given in ``rows``);
    ``cfgs``: their ``configs`` if already built."""
    cfgs = cfgs or configs(cfg, vehicles, list(rows["name"]))
    problems = [setup(c) for c in cfgs]
    space = problems[0].space
    args = {}
    for s in SPLITS:
        keys = problems[0].ensembles[s].keys
        if any(not np.array_equal(p.ensembles[s].keys, keys) for p in problems):
            raise ValueError("batch variants must share their noise keys")  # by construction
        args[s] = (
            stack([p.cfg.controller for p in problems]),
            stack([p.vehicle for p in problems]),
            stack([p.ensembles[s].scenario for p in problems]),
            keys,
        )
    z0 = np.stack([np.asarray(space.flatten(p.z0)) for p in problems])
    return Batch(cfg, rows.reset_index(drop=True), problems, space, args, z0)


_STATIC = ("method", "space", "smoothing", "remat")


@functools.partial(jax.jit, static_argnames=_STATIC)
def _step(
    states,
    controllers,
    vehicles,
    scenarios,
    keys,
    *,
    method,
    space,
    weights,
    smoothing,
    remat,
):
    """One step of every variant: the single tune's ``method.step``, vmapped over the variants'
    states, controllers, vehicles and scenarios: (states, info), each with a leading variant
    axis. It is given what a single tune's step is: the cost and gradient as optimised
    (``smoothing``), or a population's costs with the real model. A variant whose cost or
    gradient is not finite keeps its z and state."""

    settings = dict(space=space, weights=weights, remat=remat, per_member=False)

    def one(state, controller, vehicle, scenario):
        args = (controller, vehicle, scenario, keys)

        def cost_and_grad(z):
            (value, _), grad = _reverse(z, *args, smoothing=smoothing, **settings)
            return value, grad

        def population(zs):
            return _population(zs, *args, smoothing=0.0, **settings)

        return method.step(state, cost_and_grad if method.evaluates == "gradient" else population)

    return jax.vmap(one)(states, controllers, vehicles, scenarios)


@functools.partial(jax.jit, static_argnames=("space",))
def _evaluate(flat, controllers, vehicles, scenarios, keys, *, space, weights):
    """(K,) aggregate costs (``weights.risk``), (K, N) member costs and crash flags with the
    real model."""

    def one(flat, controller, vehicle, scenario):
        value, (costs, metrics) = _mean_cost(
            space.unflatten(flat), controller, vehicle, scenario, keys, space, weights, 0.0, False
        )
        return value, costs, metrics.crashed

    return jax.vmap(one)(flat, controllers, vehicles, scenarios)


def evaluate(batch: Batch, flat, split: str):
    weights = batch.cfg.weights.weighting()
    return _evaluate(flat, *batch.args[split], space=batch.space, weights=weights)


def _fingerprint(batch: Batch) -> str:
    return fingerprint(batch.cfg, batch.rows)


def fingerprint(cfg, rows: pd.DataFrame) -> str:
    """A batch job's identity: its config and its variants."""
    return json.dumps([cfg.raw, rows.astype(str).to_dict("records")], sort_keys=True)


# What the command line prints of a batch's summary.json.
SUMMARY_KEYS = ("test_cost", "variants", "iterations", "wall_s")


def search(
    batch: Batch,
    out: Path,
    resume: bool = False,
    progress: bool = True,
    stop_after: int | None = None,
    announce=None,
) -> tuple[dict, dict]:
    """Run (or continue) the batched search; returns (state, meta): ``state["selected_z"]``
    (K, P) is each variant's validation-selected point, ``meta["best_val"]`` its cost."""

    o, first = batch.cfg.optimizer, batch.problems[0]
    method = make_method(first)
    settings = dict(
        method=method,
        space=batch.space,
        weights=batch.cfg.weights.weighting(),  # traced (tuning/objective.py, Weighting)
        smoothing=o.smoothing,
        remat=o.remat,
    )
    z0 = jnp.asarray(batch.z0)
    key = jax.random.PRNGKey(batch.cfg.seed)  # every variant's: the draws of its single run
    fresh = dict(search=jax.vmap(method.init, in_axes=(0, None))(z0, key), selected_z=z0)
    ckpt = Path(out) / CHECKPOINT_DIR
    if resume:
        state, meta = checkpoint.load(ckpt, fresh)
        if meta["fingerprint"] != _fingerprint(batch):
            raise OutputError(
                f"--resume: the checkpoint in {ckpt} was written with a different "
                "config or batch file"
            )
    if announce:
        announce()
    if not resume:
        val0 = np.asarray(evaluate(batch, batch.z0, "validation")[0], dtype=float)
        state = fresh
        meta = dict(
            step=0,
            rollouts=0,
            wall_s=0.0,
            best_val=val0.tolist(),
            fingerprint=_fingerprint(batch),
            method=method.name,
            history=[
                dict(step=0, wall_s=0.0, train_cost=None, val_cost=val0.tolist(), grad_norm=None)
            ],
        )
        checkpoint.save(ckpt, state, meta)
    per_step = batch.size * method.rollouts_per_step(first.ensembles["train"].size)

    loop = driver.Search(
        step=lambda states: _step(states, *batch.args["train"], **settings),
        current=method.current,
        validate=lambda z: np.asarray(evaluate(batch, z, "validation")[0], dtype=float),
        total=n_steps(first, method),
        rollouts_per_step=lambda: per_step,
        eval_every=eval_interval(first, method),
        checkpoint_every=o.checkpoint_every,
        desc=f"tune --batch ({batch.size} variants)",
    )
    return driver.run(loop, ckpt, state, meta, progress=progress, stop_after=stop_after)


def tune_batch(
    cfg,
    rows: pd.DataFrame,
    vehicles,
    out,
    resume: bool = False,
    force: bool = False,
    progress: bool = True,
    announce=None,
    cfgs=None,
) -> dict:
    """A whole batch job into ``out``; returns the summary (also in summary.json). ``--resume``
    reads the variants back from ``out/batch.json``; ``cfgs``: the variants' ``configs`` if the
    caller already checked them."""
    out = Path(out)
    cfgs = cfgs or configs(cfg, vehicles, list(rows["name"]))  # before anything is written
    batch = None

    def start():
        nonlocal batch
        if not resume:
            io.write_text(json.dumps(cfg.raw, indent=2) + "\n", out / "config.json")
            io.write_json(variants.records(rows), out / BATCH_FILE)
        batch = build(cfg, rows, vehicles, cfgs)
        return search(batch, out, resume=resume, progress=progress, announce=announce)

    def write(state, meta):
        assert batch is not None  # start() ran first
        return write_outputs(out, batch, state, meta)

    return run_job(out, resume, force, start, write, fingerprint(cfg, rows), SUMMARY_KEYS)


def gains_frame(batch: Batch, state: dict) -> pd.DataFrame:
    """One row per variant: its fields (blank cells filled with what it flew), its tuned (and
    starting) free gains, start and tuned cost per split and test crashes."""
    space, frame = batch.space, variants.flown(batch.rows, [p.vehicle for p in batch.problems])
    results = {}
    for s in SPLITS:
        interrupt.check()
        results[s] = (evaluate(batch, batch.z0, s), evaluate(batch, state["selected_z"], s))
    for k, p in enumerate(batch.problems):
        inertia = np.asarray(p.vehicle.inertia, dtype=float)
        for tag, flat in (("start", batch.z0[k]), ("tuned", state["selected_z"][k])):
            for name, value in space.values(space.unflatten(flat)).items():
                i = space.names.index(name)
                scale = (
                    inertia[: value.size] / np.asarray(space.inertia)[: value.size]
                    if (space.per_inertia[i])
                    else 1.0
                )
                for a, v in zip(("roll", "pitch") if value.size == 2 else ("",), value * scale):
                    col = f"{name}.{a}" if a else name
                    frame.loc[k, col if tag == "tuned" else f"{col}_start"] = float(v)
    for s in SPLITS:
        (m0, _, c0), (m1, _, c1) = results[s]
        frame[f"{s}_cost_start"] = np.asarray(m0, dtype=float)
        frame[f"{s}_cost_tuned"] = np.asarray(m1, dtype=float)
        if s == "test":
            frame["test_crashes_start"] = np.asarray(c0).sum(axis=1)
            frame["test_crashes_tuned"] = np.asarray(c1).sum(axis=1)
    frame["test_members"] = batch.problems[0].ensembles["test"].size
    return frame


def history_frame(meta: dict, names: list) -> pd.DataFrame:
    """One row per step and variant: step, variant, train/validation cost, |∇|, wall time."""
    rows = []
    for h in meta["history"]:
        for k, name in enumerate(names):
            pick = {
                c: (h[c][k] if h[c] is not None else None)
                for c in ("train_cost", "val_cost", "grad_norm")
            }
            rows.append(dict(step=h["step"], variant=name, wall_s=h["wall_s"], **pick))
    return pd.DataFrame(rows)


def varied_field(rows: pd.DataFrame) -> str | None:
    """The first numeric field that differs between variants (the figure's x axis)."""
    for col in rows.columns:
        values = pd.to_numeric(rows[col], errors="coerce")
        if col != "name" and values.notna().all() and values.nunique() > 1:
            return col
    return None


def figure(frame: pd.DataFrame, free, field: str | None):
    x = pd.to_numeric(frame[field]) if field else pd.Series(range(len(frame)))
    order = np.argsort(x.to_numpy())
    with plt.rc_context(plotting.STYLE):
        n = len(free) + 1
        fig, axes = plt.subplots(1, n, figsize=(2.6 * n, 2.8), squeeze=False)
        for ax, name in zip(axes[0], free):
            cols = [c for c in (f"{name}.roll", f"{name}.pitch", name) if c in frame]
            for c, color in zip(cols, ("C0", "C1", "C0")):
                ax.plot(
                    x.iloc[order],
                    frame[c].iloc[order],
                    "o-",
                    color=color,
                    ms=3,
                    label=c.rsplit(".", 1)[-1] if c != name else None,
                )
            ax.set_title(name, fontsize=9)
            values = frame[cols].to_numpy(float)
            mid, half = float(np.mean(values)), float(np.ptp(values)) / 2
            half = max(half * 1.2, 0.05 * abs(mid))  # ±5 % at least: no magnified rounding
            ax.set_ylim(mid - half, mid + half)
            if len(cols) > 1:
                ax.legend(fontsize=7)
        ax = axes[0][-1]
        for tag, color in (("start", "C3"), ("tuned", "C0")):
            ax.plot(
                x.iloc[order],
                frame[f"test_cost_{tag}"].iloc[order],
                "o-",
                color=color,
                ms=3,
                label=f"{tag} gains",
            )
        ax.set_yscale("log")
        ax.set_title("held-out test cost [deg² s]", fontsize=9)
        ax.legend(fontsize=7)
        for ax in axes[0]:
            ax.set_xlabel(field or "variant")
        fig.tight_layout()
    return fig


def write_outputs(out: Path, batch: Batch, state: dict, meta: dict) -> dict:
    frame = gains_frame(batch, state)
    io.write_table(frame, out / "gains.parquet")
    io.write_table(history_frame(meta, list(batch.rows["name"])), out / "history.csv")
    (out / "gains").mkdir(exist_ok=True)
    for k, p in enumerate(batch.problems):
        z = batch.space.unflatten(state["selected_z"][k])
        tuned = batch.space.to_gains(z, p.cfg.start, jnp.asarray(p.vehicle.inertia))
        doc = gains_document(p.cfg, p.cfg.method, tuned, batch.space.sensor_values(z), p.vehicle)
        io.write_json(
            doc | {"variant": str(batch.rows["name"][k])},
            out / "gains" / f"{batch.rows['name'][k]}.json",
        )
    field = varied_field(batch.rows)
    plotting.save(figure(frame, batch.cfg.free, field), out / "gains_vs_field.png")
    summary = dict(
        variants=batch.size,
        controller=batch.cfg.kind,
        preset=batch.cfg.preset,
        method=str(meta["method"]),
        iterations=int(meta["step"]),
        wall_s=round(float(meta["wall_s"]), 2),
        members={s: batch.problems[0].ensembles[s].size for s in SPLITS},
        test_cost=dict(
            start=float(frame["test_cost_start"].mean()),
            tuned=float(frame["test_cost_tuned"].mean()),
        ),
        test_crashes=dict(
            start=int(frame["test_crashes_start"].sum()),
            tuned=int(frame["test_crashes_tuned"].sum()),
        ),
    )
    io.write_text(_report(summary, frame, batch.cfg, field), out / "REPORT.md")
    io.write_json(summary, out / "summary.json")  # last: its presence marks a finished run
    return summary


def _report(summary, frame, cfg, field) -> str:
    lines = [
        f"# Batch tuning — {summary['variants']} variants, controller `{cfg.kind}`, preset "
        f"`{cfg.preset}`",
        "",
        f"{summary['iterations']} {summary['method']} steps for every variant at once in "
        f"{summary['wall_s']:.1f} s of search (compile included). Each variant: its own "
        "ensembles on its vehicle, start, optimiser state and validation selection. Mean "
        f"held-out test cost {summary['test_cost']['start']:.2f} → "
        f"{summary['test_cost']['tuned']:.2f} deg² s; test crashes "
        f"{summary['test_crashes']['start']} → {summary['test_crashes']['tuned']}.",
        "",
        "| variant | " + (f"{field} | " if field else "") + "test cost start → tuned | "
        "crashes start → tuned |",
        "|---|" + ("---:|" if field else "") + "---:|---:|",
    ]
    for r in frame.to_dict("records"):
        lines.append(
            f"| {r['name']} | "
            + (f"{r[field]} | " if field else "")
            + f"{r['test_cost_start']:.2f} → {r['test_cost_tuned']:.2f} | "
            f"{r['test_crashes_start']} → {r['test_crashes_tuned']} |"
        )
    lines += [
        "",
        "![gains against the varied field](gains_vs_field.png)",
        "",
        "Every tuned gain and cost: `gains.parquet`; a variant's gains file: "
        "`gains/NAME.json` (`hexajax simulate --gains`).",
        "",
    ]
    return "\n".join(lines)


__all__ = ["Batch", "build", "configs", "search", "tune_batch"]
