"""Tables and JSON from simulation results (pandas-loadable, NaN/inf-free JSON)."""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from hexajax.config import ConfigError
from hexajax.metrics import RAD2DEG, Metrics


def trajectory_frame(traj) -> pd.DataFrame:
    """One row per sample; units in the column names."""
    n = np.asarray(traj.rotor_speed).shape[1]
    cols = {"t_s": np.asarray(traj.t)}
    for i, axis in enumerate("xyz"):
        cols[f"{axis}_m"] = np.asarray(traj.position)[:, i]
    for i, axis in enumerate("xyz"):
        cols[f"v{axis}_m_s"] = np.asarray(traj.velocity)[:, i]
    for i, name in enumerate(("roll", "pitch", "yaw")):
        cols[f"{name}_deg"] = np.asarray(traj.euler)[:, i] * RAD2DEG
    for i, name in enumerate("pqr"):
        cols[f"{name}_rad_s"] = np.asarray(traj.body_rates)[:, i]
    for i, name in enumerate("wxyz"):
        cols[f"q{name}"] = np.asarray(traj.quaternion)[:, i]
    for j in range(n):
        cols[f"rotor{j + 1}_rad_s"] = np.asarray(traj.rotor_speed)[:, j]
    for j in range(n):
        cols[f"rotor{j + 1}_cmd_rad_s"] = np.asarray(traj.rotor_command)[:, j]
    for j in range(n):
        cols[f"rotor{j + 1}_health"] = np.asarray(traj.health)[:, j]
    for i, axis in enumerate("xyz"):
        cols[f"wind_{axis}_m_s"] = np.asarray(traj.wind)[:, i]
    command = np.asarray(traj.command)
    cols["cmd_altitude_m"] = command[:, 0]
    cols["cmd_roll_deg"] = command[:, 1] * RAD2DEG
    cols["cmd_pitch_deg"] = command[:, 2] * RAD2DEG
    cols["cmd_yaw_deg"] = command[:, 3] * RAD2DEG
    cols["crashed"] = np.asarray(traj.crashed)
    return pd.DataFrame(cols)


def _json_number(x):
    x = float(x)
    return x if math.isfinite(x) else None


def metrics_dict(metrics: Metrics, window_names=None) -> dict:
    """Metrics of one flight as plain JSON: ``overall`` plus a list of ``windows``; an infinite
    recovery or crash time (never recovered / never crashed) becomes null, and so do the figures
    of a window that the flight's duration cut to nothing."""
    fields = [
        "roll_rms_deg", "pitch_rms_deg", "roll_max_abs_deg", "pitch_max_abs_deg",
        "tracking_cost", "altitude_rms_m", "altitude_max_dev_m", "control_effort",
        "saturated_fraction", "recovery_time_s",
    ]  # fmt: skip
    n = np.asarray(metrics.t_start).shape[-1]
    names = list(window_names) if window_names else [f"window_{j}" for j in range(1, n)]

    def interval(j):
        entry = {
            "t_start": _json_number(metrics.t_start[j]),
            "t_end": _json_number(metrics.t_end[j]),
        }
        empty = float(metrics.t_end[j]) <= float(metrics.t_start[j])  # window cut by the duration
        entry.update(
            {f: None if empty else _json_number(np.asarray(getattr(metrics, f))[j]) for f in fields}
        )
        return entry

    return {
        "crashed": bool(metrics.crashed),
        "crash_time_s": _json_number(metrics.crash_time_s),
        "yaw_rate_final_rad_s": _json_number(metrics.yaw_rate_final),
        "overall": interval(0),
        "windows": [dict(name=names[j - 1], **interval(j)) for j in range(1, n)],
    }


def replace_atomically(path, write) -> Path:
    """Write ``path`` through ``write(tmp)`` to a temporary sibling (same suffix, so writers that
    choose the format by suffix still do) and move it into place: readers and interrupted runs
    never see a half-written file."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    write(tmp)
    os.replace(tmp, path)
    return path


def write_table(frame: pd.DataFrame, path: Path) -> Path:
    """CSV, or Parquet when the suffix is .parquet (needs pyarrow); atomic."""
    if Path(path).suffix == ".parquet":
        return replace_atomically(path, lambda tmp: frame.to_parquet(tmp, index=False))
    return replace_atomically(path, lambda tmp: frame.to_csv(tmp, index=False))


def write_text(text: str, path: Path) -> Path:
    return replace_atomically(path, lambda tmp: tmp.write_text(text))


def write_json(obj, path: Path) -> Path:
    return write_text(json.dumps(obj, indent=2, allow_nan=False) + "\n", path)


class OutputExistsError(FileExistsError):
    pass


def refuse_existing_run(out, resume: bool = False, force: bool = False) -> None:
    """One-line ConfigError if ``out`` exists and the resumable job was told neither to resume
    it nor to replace it."""
    if Path(out).exists() and not (resume or force):
        raise ConfigError(
            f"--out: {out} already exists (use --resume to continue it, --force to replace it)"
        )


def fresh_run_directory(out, force: bool = False) -> Path:
    """Create ``out`` for a resumable job (tune, sweep); an existing one only with ``force``."""
    out = Path(out)
    refuse_existing_run(out, force=force)
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    return out


@contextlib.contextmanager
def output_directory(path: Path, force: bool = False):
    """Yield a fresh temporary directory that becomes ``path`` only if the block succeeds, so
    nothing is ever half-written; an existing ``path`` is replaced only with ``force``."""
    path = Path(path)
    if path.exists() and not force:
        raise OutputExistsError(f"--out: {path} already exists (use --force to overwrite it)")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if path.exists():
        shutil.rmtree(path)
    os.replace(tmp, path)
