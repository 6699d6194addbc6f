"""Sweep outputs: results.parquet, summary.csv, figures and REPORT.md.

Success of a member: no crash, and post-fault roll and pitch RMS errors both below
``success_rms_deg``. A crash is a *controller failure* when the fully developed faults leave
hover controllable (ACAI with yaw given up > 0, ``feasible``), and *infeasible* otherwise: no
controller could have held that vehicle.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from hexajax import io, plotting
from hexajax.schema import TURBULENCE_LEVELS

plt = plotting.plt


def add_success(frame: pd.DataFrame, threshold_deg: float) -> pd.DataFrame:
    frame = frame.copy()
    worst = np.maximum(frame["roll_rms_deg"], frame["pitch_rms_deg"])
    frame["success"] = ~frame["crashed"] & (worst < threshold_deg)
    frame["controller_failure"] = frame["crashed"] & frame["feasible"]
    frame["turbulence"] = frame["turbulence_w20"].map(_turbulence_name)
    return frame


def _turbulence_name(w20: float) -> str:
    for name, value in TURBULENCE_LEVELS.items():
        if abs(value - w20) < 1e-6:
            return name
    return f"W20={w20:g}"


def summary(frame: pd.DataFrame) -> pd.DataFrame:
    """Success rate by fault class × turbulence × controller × sensors, with crashes split."""
    g = frame.groupby(["fault_class", "turbulence", "controller", "sensors"], sort=False)
    out = g.agg(members=("member", "size"), success_rate=("success", "mean"),
                crash_rate=("crashed", "mean"), controller_failures=("controller_failure", "sum"),
                infeasible_members=("feasible", lambda s: int((~s).sum())),
                median_roll_rms_deg=("roll_rms_deg", "median"),
                median_pitch_rms_deg=("pitch_rms_deg", "median"),
                median_motor_activity=("motor_activity", "median"))  # fmt: skip
    return out.reset_index()


def _pair_matrix(frame: pd.DataFrame, controller: str, value: str, n: int):
    """(n, n) mean of ``value`` for F1 on rotor i (diagonal) and on rotors i and j (i < j)."""
    f = frame[(frame["controller"] == controller)]
    m = np.full((n, n), np.nan)
    single = f[f["fault_class"] == "1×F1"].groupby("rotor_a")[value].mean()
    for r, v in single.items():
        m[r - 1, r - 1] = v
    double = f[f["fault_class"] == "2×F1"].groupby(["rotor_a", "rotor_b"])[value].mean()
    for (a, b), v in double.items():
        i, j = sorted((a - 1, b - 1))
        m[i, j] = v
    return m


def _feasible_matrix(frame: pd.DataFrame, n: int):
    m = np.ones((n, n), bool)
    d = frame[frame["fault_class"] == "2×F1"].groupby(["rotor_a", "rotor_b"])["feasible"].all()
    for (a, b), v in d.items():
        i, j = sorted((a - 1, b - 1))
        m[i, j] = v
    return m


def pair_heatmaps(frame: pd.DataFrame, n_rotors: int | None = None):
    """Success rate for every failed rotor (diagonal) and pair of failed rotors, per controller;
    × marks pairs where hover is infeasible (ACAI ≤ 0 with yaw given up). ``n_rotors``: the
    vehicle's (default: the highest rotor that failed in the table)."""
    controllers = list(dict.fromkeys(frame["controller"]))
    n = n_rotors or max(int(frame[["rotor_a", "rotor_b"]].to_numpy().max()), 1)
    feasible = _feasible_matrix(frame, n)
    with plt.rc_context(plotting.STYLE):
        fig, axes = plt.subplots(1, len(controllers), figsize=(3.2 * len(controllers), 3.0),
                                 squeeze=False)  # fmt: skip
        for ax, c in zip(axes[0], controllers):
            m = _pair_matrix(frame, c, "success", n)
            im = ax.imshow(m, vmin=0, vmax=1, cmap="RdYlGn")
            for i in range(n):
                for j in range(i, n):
                    if not np.isnan(m[i, j]):
                        mark = "" if feasible[i, j] else "×\n"
                        ax.text(j, i, f"{mark}{m[i, j]:.2f}", ha="center", va="center",
                                fontsize=6)  # fmt: skip
            ax.set_xticks(range(n), range(1, n + 1))
            ax.set_yticks(range(n), range(1, n + 1))
            ax.set_xlabel("failed rotor j")
            ax.set_ylabel("failed rotor i")
            ax.set_title(f"{c}: success rate (F1)")
            ax.grid(False)
        fig.colorbar(im, ax=axes[0].tolist(), shrink=0.8)
    return fig


def success_vs_wind(frame: pd.DataFrame):
    with plt.rc_context(plotting.STYLE):
        fig, ax = plt.subplots(figsize=(5.0, 3.2))
        feasible = frame[frame["feasible"]]
        for k, (c, f) in enumerate(feasible.groupby(_flown_by(feasible), sort=False)):
            r = f.groupby("turbulence_w20")["success"].mean()
            ax.plot(r.index, r.values, "o-", color=f"C{k}", label=c)
        ax.set_xlabel("Dryden intensity W20 [m/s]")
        ax.set_ylabel("success rate (feasible cases)")
        ax.set_ylim(-0.02, 1.02)
        ax.legend()
        fig.tight_layout()
    return fig


def error_vs_alpha(frame: pd.DataFrame):
    """Median post-fault attitude RMS (worse axis) of single F2 faults vs degradation α."""
    f2 = frame[frame["fault_class"] == "1×F2"].copy()
    with plt.rc_context(plotting.STYLE):
        fig, ax = plt.subplots(figsize=(5.0, 3.2))
        if len(f2):
            f2["worst_rms_deg"] = np.maximum(f2["roll_rms_deg"], f2["pitch_rms_deg"])
            for k, (c, f) in enumerate(f2.groupby(_flown_by(f2), sort=False)):
                r = f.groupby("alpha")["worst_rms_deg"].median()
                ax.plot(r.index, r.values, "o-", color=f"C{k}", label=c)
            ax.legend()
        ax.set_xlabel("remaining rotor effectiveness α (single F2 fault)")
        ax.set_ylabel("median post-fault RMS error [deg]")
        ax.set_yscale("log")
        fig.tight_layout()
    return fig


def write(out: Path, cfg, frame: pd.DataFrame, wall_s: float, peak_rss_mb: float) -> dict:
    out = Path(out)
    frame = add_success(frame, cfg.success_rms_deg)
    io.write_table(frame, out / "results.parquet")
    table = summary(frame)
    io.write_table(table, out / "summary.csv")
    plotting.save(pair_heatmaps(frame, cfg.vehicle.n_rotors), out / "pair_heatmaps.png")
    plotting.save(success_vs_wind(frame), out / "success_vs_wind.png")
    plotting.save(error_vs_alpha(frame), out / "error_vs_alpha.png")
    crashes = frame[frame["crashed"]]
    info = dict(members=len(frame), wall_s=round(wall_s, 2), peak_rss_mb=round(peak_rss_mb),
                success_rate=float(frame["success"].mean()), crashes=len(crashes),
                controller_failures=int(crashes["feasible"].sum()),
                infeasible_crashes=int((~crashes["feasible"]).sum()),
                infeasible_members=int((~frame["feasible"]).sum()))  # fmt: skip
    by_controller = frame.groupby(_flown_by(frame), sort=False).agg(
        success_rate=("success", "mean"), crashes=("crashed", "sum"),
        controller_failures=("controller_failure", "sum"))  # fmt: skip
    info["by_controller"] = {c: {k: float(v) for k, v in row.items()}
                             for c, row in by_controller.iterrows()}  # fmt: skip
    io.write_json(info, out / "summary.json")
    io.write_text(_report(cfg, frame, table, info), out / "REPORT.md")
    return info


def _flown_by(frame: pd.DataFrame) -> pd.Series:
    """What flew each member: its controller, and its sensor preset when the sweep has several
    (e.g. "tdc (typical)")."""
    if frame["sensors"].nunique() == 1:
        return frame["controller"].rename("controller")
    return (frame["controller"] + " (" + frame["sensors"] + ")").rename("controller")


def fdi_table(frame: pd.DataFrame) -> pd.DataFrame:
    """Per controller with fault detection (hexajax.control.fdi) and fault class: the share of
    members whose first isolation was a faulty rotor, the median detection delay, the share of
    members with a false alarm and the dead or reversed rotors missed."""
    f = frame[frame["controller"].str.contains(r"\+fdi", regex=True)]
    if f.empty:
        return pd.DataFrame()
    g = f.assign(isolated=np.isfinite(f["fdi_delay_s"]), false_alarm=f["fdi_false_alarms"] > 0)
    return g.groupby(["controller", "fault_class"], sort=False).agg(
        members=("member", "size"), isolated=("isolated", "mean"),
        median_delay_s=("fdi_delay_s", lambda s: float(np.median(s[np.isfinite(s)]))
                        if np.isfinite(s).any() else np.nan),
        false_alarm_rate=("false_alarm", "mean"), missed=("fdi_missed", "sum"),
    ).reset_index()  # fmt: skip


def _delay(seconds: float) -> str:
    return "—" if np.isnan(seconds) else f"{seconds:.3f}"


def _report(cfg, frame, table, info) -> str:
    by_class = frame.groupby([frame["fault_class"], _flown_by(frame)], sort=False).agg(
        members=("member", "size"), success=("success", "mean"), crashes=("crashed", "sum"),
        controller_failures=("controller_failure", "sum"),
        infeasible=("feasible", lambda s: int((~s).sum())))  # fmt: skip
    lines = [
        f"# Robustness sweep — preset `{cfg.preset}`", "",
        f"{info['members']} flights of {cfg.duration:g} s ({len(cfg.faults)} fault sets, "
        f"controllers {', '.join(c.name for c in cfg.controllers)}) in {info['wall_s']:.1f} s "
        f"(compile included; peak resident memory {info['peak_rss_mb']} MB). Success: no crash "
        f"and post-fault roll and pitch RMS < {cfg.success_rms_deg:g}° "
        f"(manoeuvre: {cfg.manoeuvre}).", "",
        f"Crashes: {info['crashes']}, of which **{info['controller_failures']} controller "
        f"failures** (hover was feasible: ACAI with yaw given up > 0) and "
        f"{info['infeasible_crashes']} in infeasible cases ({info['infeasible_members']} members "
        "are infeasible: no controller can hold them). Reversed rotors (F4) count as η = 0 for "
        "the index, which is optimistic: a fault-unaware allocator drives a reversed rotor harder.",
        "", "| fault class | controller | members | success rate | crashes | controller failures "
        "| infeasible members |", "|---|---|---:|---:|---:|---:|---:|",
    ]  # fmt: skip
    for (fc, c), r in by_class.iterrows():
        lines.append(f"| {fc} | {c} | {int(r['members'])} | {r['success']:.3f} | "
                     f"{int(r['crashes'])} | {int(r['controller_failures'])} | "
                     f"{int(r['infeasible'])} |")  # fmt: skip
    detection = fdi_table(frame)
    if not detection.empty:
        lines += ["", "Fault detection and isolation (controllers with +fdi): isolated = the first "
                  "isolation hit a faulty rotor; false alarms = members that isolated a healthy "
                  "rotor; missed = dead or reversed rotors left working.", "",
                  "| controller | fault class | members | isolated | median delay [s] | "
                  "false-alarm rate | missed |", "|---|---|---:|---:|---:|---:|---:|"]  # fmt: skip
        for _, r in detection.iterrows():
            lines.append(f"| {r['controller']} | {r['fault_class']} | {int(r['members'])} | "
                         f"{r['isolated']:.3f} | {_delay(r['median_delay_s'])} | "
                         f"{r['false_alarm_rate']:.3f} | {int(r['missed'])} |")  # fmt: skip
    lines += ["", "![pairs](pair_heatmaps.png)", "", "![wind](success_vs_wind.png)", "",
              "![alpha](error_vs_alpha.png)", "",
              "Tables: `results.parquet` (one row per flight), `summary.csv` (by fault class × "
              "turbulence × controller × sensors).", ""]  # fmt: skip
    return "\n".join(lines)
