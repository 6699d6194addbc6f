"""Tables and JSON from simulation results (pandas-loadable, NaN/inf-free JSON)."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pandas as pd

from hexajax.metrics import CRASH_REASONS, RAD2DEG, WINDOWED, Metrics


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
    for i, name in enumerate(("roll", "pitch", "yaw")):  # what the controller read
        cols[f"{name}_read_deg"] = np.asarray(traj.euler_read)[:, i] * RAD2DEG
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


def crash_reason_name(code) -> str:
    return CRASH_REASONS[int(code)]


def metrics_dict(metrics: Metrics, window_names=None) -> dict:
    """Metrics of one flight as plain JSON: ``overall`` plus a list of ``windows``; an infinite
    recovery or crash time (never recovered / never crashed) becomes null, and so do the figures
    of a window that the flight never reached (its duration ended first) or that starts after the
    crash (its ``status`` says which: "flown", "crashed" (the crash happened inside it),
    "after_crash", "not_reached"), so that no such window reads as perfect tracking. The whole
    flight's ``recovery_time_s`` is null: it starts in the band, so a number would mean nothing."""
    n = np.asarray(metrics.t_start).shape[-1]
    names = list(window_names) if window_names else [f"window_{j}" for j in range(1, n)]

    crash_time = float(metrics.crash_time_s) if bool(metrics.crashed) else math.inf
    flown = np.broadcast_to(np.asarray(metrics.flown), (n,))

    def interval(j):
        t0, t1 = float(metrics.t_start[j]), float(metrics.t_end[j])
        reached = t1 > t0 and flown[j]
        status = (
            "after_crash"
            if crash_time <= t0
            else "not_reached"
            if not reached
            else "crashed"
            if crash_time < t1
            else "flown"
        )
        empty = status in ("not_reached", "after_crash")
        entry = {"t_start": _json_number(t0), "t_end": _json_number(t1), "status": status}
        entry.update(
            {
                f: None if empty else _json_number(np.asarray(getattr(metrics, f))[j])
                for f in WINDOWED
            }
        )
        return entry

    return {
        "crashed": bool(metrics.crashed),
        "crash_time_s": _json_number(metrics.crash_time_s),
        "crash_reason": crash_reason_name(metrics.crash_reason),
        "yaw_rate_final_rad_s": _json_number(metrics.yaw_rate_final_rad_s),
        "isolated_rotors": [i + 1 for i in range(32) if int(metrics.fdi_rotors) >> i & 1],
        "isolation_delay_s": _json_number(metrics.fdi_delay_s),
        "false_alarms": int(metrics.fdi_false_alarms),
        "overall": interval(0),
        "windows": [dict(name=names[j - 1], **interval(j)) for j in range(1, n)],
    }


def replace_atomically(path, write) -> Path:
    """Write ``path`` through ``write(tmp)`` to a temporary sibling and move it into place:
    readers and interrupted runs never see a half-written file. The temporary name is unique
    (``mkstemp``: created here, never a user's file) and keeps the suffix, so that writers that
    choose the format by suffix still do."""
    import tempfile

    from hexajax.rundir import umask

    path = Path(path)
    fd, name = tempfile.mkstemp(
        prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}", dir=path.parent
    )
    os.close(fd)
    tmp = Path(name)
    try:
        os.chmod(tmp, 0o666 & ~umask())  # like any file the user creates (mkstemp: 0600)
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def write_table(frame: pd.DataFrame, path: Path) -> Path:
    """CSV, or Parquet when the suffix is .parquet (needs pyarrow); atomic."""
    if Path(path).suffix == ".parquet":
        return replace_atomically(path, lambda tmp: frame.to_parquet(tmp, index=False))
    return replace_atomically(path, lambda tmp: frame.to_csv(tmp, index=False))


def markdown_table(frame: pd.DataFrame) -> str:
    """A Markdown table of ``frame``: its columns as the header, each row's values as str."""
    header = "| " + " | ".join(frame.columns) + " |\n|" + "---|" * len(frame.columns) + "\n"
    return header + "".join("| " + " | ".join(str(v) for v in r) + " |\n" for r in frame.to_numpy())


def write_text(text: str, path: Path) -> Path:
    return replace_atomically(path, lambda tmp: tmp.write_text(text))


def write_json(obj, path: Path) -> Path:
    return write_text(json.dumps(obj, indent=2, allow_nan=False) + "\n", path)
