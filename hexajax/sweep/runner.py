"""Run a sweep as fixed-size vmapped chunks, sharded over every device, with streamed metrics.

Each finished chunk is written at once (``chunks/chunk-NNNNN.parquet``, atomically), so an
interrupted sweep loses at most the chunk in flight and ``resume`` skips every chunk on disk.
All chunks have the same size (the last one of each controller is padded by repeating its last
member; padding rows are dropped), so one compiled function serves the whole sweep per
controller kind.
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pandas as pd

from hexajax import interrupt, kernel, memory, rundir, sharding
from hexajax.ensemble import POST_FAULT, PRE_FAULT
from hexajax.errors import ConfigError
from hexajax.gains_file import paper_controller
from hexajax.gains_file import read as read_gains
from hexajax.io import write_json, write_table
from hexajax.metrics import CRASH_REASONS, Metrics, overshoot_pct
from hexajax.rollout import simulate_ensemble
from hexajax.sweep.plan import keys, members, scenarios
from hexajax.userfiles import load_json

CHUNKS = "chunks"
MANIFEST = "sweep.json"
BYTES_PER_MEMBER = 256 * 1024  # generous: XLA temporaries of one step, noise block, metrics
MIN_CHUNK, MAX_CHUNK = 256, 8192


class SweepInterrupted(Exception):
    """Raised after Ctrl-C or SIGTERM; every finished chunk is on disk."""

    def __init__(self, out: str, signum: int = 2):
        super().__init__(out)
        self.signum = signum


def chunk_size(requested: int, n_members: int, devices: int) -> int:
    """``requested`` (0: a quarter of the available memory at BYTES_PER_MEMBER, within
    [256, 8192]), never above what the sweep needs, rounded up to a multiple of the devices."""
    size = requested or int(
        np.clip(memory.available() // 4 // BYTES_PER_MEMBER, MIN_CHUNK, MAX_CHUNK)
    )
    size = min(size, max(n_members, 1))
    return -(-size // devices) * devices


def controller_of(spec, vehicle):
    base = paper_controller(spec.kind, vehicle)
    if not spec.gains_file:
        return base
    return read_gains(spec.gains_file, base, "controllers", vehicle=vehicle)


def metric_columns(m: Metrics) -> dict:
    """Per-member columns (window after the first fault, plus flight-level flags)."""
    post = {
        k: getattr(m, k)[:, POST_FAULT]
        for k in (
            "roll_rms_deg",
            "pitch_rms_deg",
            "roll_max_abs_deg",
            "pitch_max_abs_deg",
            "tracking_cost_deg2s",
            "altitude_rms_m",
            "altitude_max_dev_m",
            "recovery_time_s",
        )
    }
    overshoot = overshoot_pct(m, PRE_FAULT)
    return dict(
        crashed=m.crashed,
        crash_time_s=m.crash_time_s,
        crash_reason=m.crash_reason,
        **post,
        pre_fault_roll_rms_deg=m.roll_rms_deg[:, PRE_FAULT],
        pre_fault_pitch_rms_deg=m.pitch_rms_deg[:, PRE_FAULT],
        # the furthest past a +5° tilt step before the fault, in % of the step (0 without steps)
        pre_fault_roll_overshoot_pct=overshoot[:, 0],
        pre_fault_pitch_overshoot_pct=overshoot[:, 1],
        control_effort=m.control_effort[:, 0],
        saturated_fraction=m.saturated_fraction[:, 0],
        motor_activity=m.motor_activity[:, 0],
        estimate_error_deg=m.estimate_error_deg[:, 0],
        yaw_rate_final_rad_s=m.yaw_rate_final_rad_s,
        horizontal_max_dev_m=m.horizontal_max_dev_m[:, 0],
        fdi_rotors=m.fdi_rotors,
        fdi_time_s=m.fdi_time_s,
        fdi_delay_s=m.fdi_delay_s,
        fdi_false_alarms=m.fdi_false_alarms,
        fdi_missed=m.fdi_missed,
    )


def plan_chunks(plan: pd.DataFrame, size: int) -> list[np.ndarray]:
    """Row positions of each chunk: consecutive, never mixing controllers."""
    chunks = []
    for _, rows in plan.groupby("controller", sort=False):
        pos = rows.index.to_numpy()
        chunks += [pos[i : i + size] for i in range(0, len(pos), size)]
    return chunks


def _fingerprint(cfg) -> str:
    return json.dumps(cfg.raw, sort_keys=True, default=str)


MANIFEST_KEYS = {"fingerprint": str, "chunk_size": int, "chunks": int, "members": int}


def read_manifest(out: Path) -> dict:
    """The sweep.json of ``out`` (one line naming it if missing, damaged or foreign)."""
    path = out / MANIFEST
    if not path.exists():
        raise ConfigError(f"--resume: no sweep to continue in {out} ({MANIFEST} missing)")
    manifest = load_json(path, "--resume")
    for key, kind in MANIFEST_KEYS.items():
        if not isinstance(manifest.get(key), kind) or isinstance(manifest.get(key), bool):
            raise ConfigError(
                f"--resume: {path} is not a hexajax sweep manifest (bad or missing {key!r})"
            )
    wall = manifest.get("wall_s", 0.0)
    if isinstance(wall, bool) or not isinstance(wall, (int, float)) or not 0 <= wall < 1e9:
        raise ConfigError(f"--resume: {path} is not a hexajax sweep manifest (bad 'wall_s')")
    return manifest


def check_resumable(out: Path, cfg) -> dict:
    """The manifest of the sweep in ``out``, if ``cfg`` is the config it was started with."""
    rundir.check_out(out, resume=True)
    old = read_manifest(out)
    if old["fingerprint"] != _fingerprint(cfg):
        raise ConfigError(f"--resume: {out} was started with a different sweep config")
    return old


def _prepare(out: Path, cfg, resume: bool, force: bool, size: int, n_chunks: int):
    manifest = dict(
        fingerprint=_fingerprint(cfg),
        chunk_size=size,
        chunks=n_chunks,
        members=cfg.size,
        wall_s=0.0,
        config=dict(raw=cfg.raw, base_dir=str(cfg.base_dir)),
    )
    if resume:
        old = check_resumable(out, cfg)
        if old["chunk_size"] != size:
            raise ConfigError(
                f"--resume: {out} used chunk_size {old['chunk_size']}; set "
                f"chunk_size = {old['chunk_size']} to continue it"
            )
        (out / CHUNKS).mkdir(exist_ok=True)
        return
    rundir.fresh(out, force, command="sweep")
    (out / CHUNKS).mkdir()
    write_json(manifest, out / MANIFEST)


def add_wall_time(out: Path, seconds: float) -> float:
    """Add this call's computing time to the manifest; returns the sweep's total, so that a
    resumed sweep reports the time its flights took, not the time of the last call."""
    manifest = read_manifest(Path(out))
    total = float(manifest.get("wall_s", 0.0)) + seconds
    write_json(dict(manifest, wall_s=total), Path(out) / MANIFEST)
    return total


def chunk_path(out: Path, i: int) -> Path:
    return Path(out) / CHUNKS / f"chunk-{i:05d}.parquet"


METRIC_COLUMNS = {
    "crashed": "b",
    "crash_time_s": "f",
    "crash_reason": "O",
    "roll_rms_deg": "f",
    "pitch_rms_deg": "f",
    "roll_max_abs_deg": "f",
    "pitch_max_abs_deg": "f",
    "tracking_cost_deg2s": "f",
    "altitude_rms_m": "f",
    "altitude_max_dev_m": "f",
    "recovery_time_s": "f",
    "pre_fault_roll_rms_deg": "f",
    "pre_fault_pitch_rms_deg": "f",
    "pre_fault_roll_overshoot_pct": "f",
    "pre_fault_pitch_overshoot_pct": "f",
    "control_effort": "f",
    "saturated_fraction": "f",
    "motor_activity": "f",
    "estimate_error_deg": "f",
    "yaw_rate_final_rad_s": "f",
    "horizontal_max_dev_m": "f",
    "fdi_rotors": "i",
    "fdi_time_s": "f",
    "fdi_delay_s": "f",
    "fdi_false_alarms": "i",
    "fdi_missed": "i",
}


def chunk_ok(path: Path, rows: pd.DataFrame) -> bool:
    """Whether a chunk on disk is whole and ours: readable, holding exactly the plan's rows
    (same members, same axis values) and every metric column with its kind of values."""
    try:
        frame = pd.read_parquet(path)
    except Exception:  # noqa: BLE001 - any damage (truncation, foreign file) means recompute
        return False
    expected = list(rows.columns) + list(METRIC_COLUMNS)
    if list(frame.columns) != expected or len(frame) != len(rows):
        return False
    for name, kind in METRIC_COLUMNS.items():
        if frame[name].dtype.kind != kind:
            return False
    plan_part = rows.reset_index(drop=True)
    return all(frame[c].equals(plan_part[c]) for c in ("member", "controller", "faults"))


def _before_overshoot(path: Path) -> bool:
    """Whether a chunk is whole but for the overshoot columns: an earlier version's."""
    try:
        columns = set(pd.read_parquet(path).columns)
    except Exception:  # noqa: BLE001 - damaged: said as such
        return False
    added = {"pre_fault_roll_overshoot_pct", "pre_fault_pitch_overshoot_pct"}
    return not columns & added and set(METRIC_COLUMNS) - columns == added


def done_chunks(out: Path, plan: pd.DataFrame, chunks) -> set[int]:
    """Indices of the chunks already on disk and whole; damaged ones are removed (and said)."""
    done = set()
    for i, positions in enumerate(chunks):
        path = chunk_path(out, i)
        if not path.exists():
            continue
        if chunk_ok(path, plan.iloc[positions]):
            done.add(i)
        else:
            why = (
                "was written by a hexajax before the overshoot columns (2026-12-25)"
                if _before_overshoot(path)
                else "is damaged or incomplete"
            )
            print(f"hexajax sweep: {path} {why}; recomputing it", file=sys.stderr)
            path.unlink()
    return done


def _agreed_done_chunks(out, plan, chunks, lead) -> set[int]:
    """The finished chunks as process 0 sees them, the same in every process (their chunk
    calls are collective: a process that skipped a different chunk would wait forever)."""
    done = done_chunks(out, plan, chunks) if lead else set()
    if jax.process_count() == 1:
        return done
    from jax.experimental import multihost_utils

    mask = np.zeros(len(chunks), np.int32)
    mask[sorted(done)] = 1
    return set(np.flatnonzero(multihost_utils.broadcast_one_to_all(mask)).tolist())


def run_chunk(cfg, vehicle, plan, positions, size, controller, shard):
    """Metrics columns of the rows at ``positions`` (padded to ``size`` for the call)."""
    padded = np.concatenate([positions, np.full(size - len(positions), positions[-1])])
    rows = plan.iloc[padded]
    batch, k = scenarios(cfg, vehicle, rows), keys(cfg, rows)
    if shard:
        batch, k = sharding.shard_members((batch, k))
    metrics = simulate_ensemble(vehicle, controller, batch, k)
    columns = metric_columns(sharding.gather(metrics))
    frame = plan.iloc[positions].reset_index(drop=True)
    for name, values in columns.items():
        frame[name] = np.asarray(values)[: len(positions)]
    frame["crash_reason"] = np.asarray(CRASH_REASONS, dtype=object)[frame["crash_reason"]]
    return frame


def run(
    cfg, out, resume=False, force=False, progress=True, vehicle=None, stop_after=None, shard=True
) -> pd.DataFrame:
    """Run (or continue) a sweep into ``out``; returns the full results table.

    ``stop_after``: stop after this many new chunks (tests of resume); ``shard=False`` keeps
    every chunk on the default device (the reference for the sharded path)."""
    out = Path(out)
    vehicle = vehicle or cfg.vehicle
    plan = members(cfg, vehicle)
    # The fused kernel runs a thread per core itself, and XLA does not partition its call (it
    # would gather every member onto each device): in one process its sweep is not sharded.
    shard = shard and not (kernel.backend() == "kernel" and jax.process_count() == 1)
    devices = sharding.device_count() if shard else 1
    size = chunk_size(cfg.chunk_size, len(plan), devices)
    chunks = plan_chunks(plan, size)
    lead = jax.process_index() == 0  # with several processes only process 0 writes
    with rundir.claim(out) if lead else contextlib.nullcontext():
        if lead:  # under the claim: a sweep in use is never replaced
            _prepare(out, cfg, resume, force, size, len(chunks))
        return _run_chunks(cfg, out, vehicle, plan, chunks, size, shard, progress, stop_after, lead)


def _run_chunks(cfg, out, vehicle, plan, chunks, size, shard, progress, stop_after, lead):
    from tqdm.auto import tqdm

    controllers = {c.name: controller_of(c, vehicle) for c in cfg.controllers}
    done = _agreed_done_chunks(out, plan, chunks, lead)
    bar = tqdm(
        total=len(plan),
        initial=sum(len(chunks[i]) for i in done),
        unit="member",
        desc="sweep",
        disable=not (progress and lead),
        dynamic_ncols=True,
    )
    new = 0
    start = time.perf_counter()
    try:
        for i, positions in enumerate(chunks):
            if i in done:
                continue
            if stop_after is not None and new >= stop_after:
                break
            interrupt.check()
            name = plan["controller"].iloc[positions[0]]
            frame = run_chunk(cfg, vehicle, plan, positions, size, controllers[name], shard)
            if lead:
                write_table(frame, chunk_path(out, i))
            new += 1
            bar.update(len(positions))
            bar.set_postfix(members_per_s=f"{bar.n / max(time.perf_counter() - start, 1e-9):.0f}")
    except KeyboardInterrupt as e:
        if lead:
            add_wall_time(out, time.perf_counter() - start)
        raise SweepInterrupted(str(out), interrupt.signum_of(e)) from None
    finally:
        bar.close()
    if not lead:
        return None
    add_wall_time(out, time.perf_counter() - start)
    return collect(out, len(chunks))


def collect(out: Path, n_chunks: int) -> pd.DataFrame | None:
    """The results of every chunk on disk, in member order (None if some are missing)."""
    paths = [chunk_path(out, i) for i in range(n_chunks)]
    if not all(p.exists() for p in paths):
        return None
    return pd.concat([pd.read_parquet(p) for p in paths], ignore_index=True)
