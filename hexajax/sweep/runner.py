"""Run a sweep as fixed-size vmapped chunks, sharded over every device, with streamed metrics.

Each finished chunk is written at once (``chunks/chunk-NNNNN.parquet``, atomically), so an
interrupted sweep loses at most the chunk in flight and ``resume`` skips every chunk on disk.
All chunks have the same size (the last one of each controller is padded by repeating its last
member; padding rows are dropped), so one compiled function serves the whole sweep per
controller kind.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import jax
import numpy as np
import pandas as pd

from hexajax import sharding
from hexajax.config import ConfigError
from hexajax.control import PID, TDC
from hexajax.gains_file import read as read_gains
from hexajax.io import fresh_run_directory, write_table
from hexajax.metrics import Metrics
from hexajax.rollout import simulate_ensemble
from hexajax.sweep.plan import keys, members, scenarios
from hexajax.vehicle import VehicleParams

CHUNKS = "chunks"
MANIFEST = "sweep.json"
POST = 2  # metric window after the first fault
BYTES_PER_MEMBER = 256 * 1024  # generous: XLA temporaries of one step, noise block, metrics
MIN_CHUNK, MAX_CHUNK = 256, 8192


class SweepInterrupted(Exception):
    """Raised after Ctrl-C; every finished chunk is on disk."""


def available_memory() -> int:
    """Bytes the chunk may use: the first device's free memory if it reports one (GPU), else the
    host's available memory."""
    stats = getattr(jax.devices()[0], "memory_stats", lambda: None)()
    if stats and "bytes_limit" in stats:
        return int(stats["bytes_limit"] - stats.get("bytes_in_use", 0)) * jax.local_device_count()
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - non-Linux
        return 2**31


def chunk_size(requested: int, n_members: int, devices: int) -> int:
    """``requested`` (0: a quarter of the available memory at BYTES_PER_MEMBER, within
    [256, 8192]), never above what the sweep needs, rounded up to a multiple of the devices."""
    size = requested or int(np.clip(available_memory() // 4 // BYTES_PER_MEMBER, MIN_CHUNK,
                                    MAX_CHUNK))  # fmt: skip
    size = min(size, max(n_members, 1))
    return -(-size // devices) * devices


def controller_of(spec, vehicle):
    if spec.kind == "pid":
        return PID.paper(vehicle)
    tdc = TDC.paper(vehicle)
    return TDC(read_gains(spec.gains_file, tdc.gains)) if spec.gains_file else tdc


def metric_columns(m: Metrics) -> dict:
    """Per-member columns (window after the first fault, plus flight-level flags)."""
    post = {k: getattr(m, k)[:, POST] for k in (
        "roll_rms_deg", "pitch_rms_deg", "roll_max_abs_deg", "pitch_max_abs_deg", "tracking_cost",
        "altitude_rms_m", "altitude_max_dev_m", "recovery_time_s")}  # fmt: skip
    return dict(
        crashed=m.crashed, crash_time_s=m.crash_time_s, **post,
        pre_fault_roll_rms_deg=m.roll_rms_deg[:, 1], pre_fault_pitch_rms_deg=m.pitch_rms_deg[:, 1],
        control_effort=m.control_effort[:, 0], saturated_fraction=m.saturated_fraction[:, 0],
        yaw_rate_final=m.yaw_rate_final,
    )  # fmt: skip


def plan_chunks(plan: pd.DataFrame, size: int) -> list[np.ndarray]:
    """Row positions of each chunk: consecutive, never mixing controllers."""
    chunks = []
    for _, rows in plan.groupby("controller", sort=False):
        pos = rows.index.to_numpy()
        chunks += [pos[i : i + size] for i in range(0, len(pos), size)]
    return chunks


def _fingerprint(cfg) -> str:
    return json.dumps(cfg.raw, sort_keys=True, default=str)


def _prepare(out: Path, cfg, resume: bool, force: bool, size: int, n_chunks: int):
    manifest = dict(fingerprint=_fingerprint(cfg), chunk_size=size, chunks=n_chunks,
                    members=cfg.size)  # fmt: skip
    if resume:
        path = out / MANIFEST
        if not path.exists():
            raise ConfigError(f"--resume: no sweep to continue in {out} ({MANIFEST} missing)")
        old = json.loads(path.read_text())
        if old["fingerprint"] != manifest["fingerprint"]:
            raise ConfigError(f"--resume: {out} was started with a different sweep config")
        if old["chunk_size"] != size:
            raise ConfigError(f"--resume: {out} used chunk_size {old['chunk_size']}; set "
                              f"chunk_size = {old['chunk_size']} to continue it")  # fmt: skip
        return
    fresh_run_directory(out, force)
    (out / CHUNKS).mkdir()
    (out / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n")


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
    return frame


def run(cfg, out, resume=False, force=False, progress=True, vehicle=None, stop_after=None,
        shard=True) -> pd.DataFrame:  # fmt: skip
    """Run (or continue) a sweep into ``out``; returns the full results table.

    ``stop_after``: stop after this many new chunks (tests of resume); ``shard=False`` keeps
    every chunk on the default device (the reference for the sharded path)."""
    from tqdm.auto import tqdm

    out = Path(out)
    vehicle = vehicle or VehicleParams.default()
    plan = members(cfg, vehicle)
    devices = sharding.device_count() if shard else 1
    size = chunk_size(cfg.chunk_size, len(plan), devices)
    chunks = plan_chunks(plan, size)
    lead = jax.process_index() == 0  # with several processes only process 0 writes
    if lead:
        _prepare(out, cfg, resume, force, size, len(chunks))
    controllers = {c.name: controller_of(c, vehicle) for c in cfg.controllers}
    # decided once, so that every process runs the same chunks (their calls are collective)
    done = {i for i in range(len(chunks)) if (out / CHUNKS / f"chunk-{i:05d}.parquet").exists()}
    bar = tqdm(total=len(plan), initial=sum(len(chunks[i]) for i in done), unit="member",
               desc="sweep", disable=not (progress and lead), dynamic_ncols=True)  # fmt: skip
    new = 0
    start = time.perf_counter()
    try:
        for i, positions in enumerate(chunks):
            path = out / CHUNKS / f"chunk-{i:05d}.parquet"
            if i in done:
                continue
            if stop_after is not None and new >= stop_after:
                break
            name = plan["controller"].iloc[positions[0]]
            frame = run_chunk(cfg, vehicle, plan, positions, size, controllers[name], shard)
            if lead:
                write_table(frame, path)
            new += 1
            bar.update(len(positions))
            bar.set_postfix(members_per_s=f"{bar.n / max(time.perf_counter() - start, 1e-9):.0f}")
    except KeyboardInterrupt:
        raise SweepInterrupted(str(out)) from None
    finally:
        bar.close()
    return collect(out, len(chunks)) if lead else None


def collect(out: Path, n_chunks: int) -> pd.DataFrame | None:
    """The results of every chunk on disk, in member order (None if some are missing)."""
    paths = [Path(out) / CHUNKS / f"chunk-{i:05d}.parquet" for i in range(n_chunks)]
    if not all(p.exists() for p in paths):
        return None
    return pd.concat([pd.read_parquet(p) for p in paths], ignore_index=True)
