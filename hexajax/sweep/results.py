"""Sweep outputs: results.parquet, summary.csv, figures and REPORT.md.

Success of a member: no crash, and post-fault roll and pitch RMS errors both below
``success_rms_deg``. A crash is a *controller failure* when the fully developed faults leave
hover controllable (ACAI with yaw given up > 0, ``feasible``), and *infeasible* otherwise: no
controller could have held that vehicle.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from hexajax import io, plotting
from hexajax.schema import TURBULENCE_LEVELS
from hexajax.sweep.figures import (
    FACETS,
    condition_label,
    error_vs_alpha,
    pair_heatmaps,
    success_vs_wind,
    varied,
)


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


def summary_keys(frame: pd.DataFrame) -> list[str]:
    """Fault class, turbulence, controller, sensors and every other varied condition axis
    (onset, gust, shear, mass and inertia scales: ``figures.varied``): nothing varied is pooled."""
    return [
        "fault_class",
        "turbulence",
        "controller",
        "sensors",
        *varied(frame, exclude=("turbulence", "sensors")),
    ]


OVERSHOOT = ("pre_fault_roll_overshoot_pct", "pre_fault_pitch_overshoot_pct")


def summary(frame: pd.DataFrame) -> pd.DataFrame:
    """Success rate by fault class × turbulence × controller × sensors (× any other varied
    condition), with crashes split; the median fault-free overshoot where the manoeuvre has
    tilt steps (``manoeuvre = "steps"``)."""
    g = frame.groupby(summary_keys(frame), sort=False)
    handling = {}
    if set(OVERSHOOT) <= set(frame) and frame[list(OVERSHOOT)].notna().any().any():
        handling = dict(
            median_roll_overshoot_pct=(OVERSHOOT[0], "median"),
            median_pitch_overshoot_pct=(OVERSHOOT[1], "median"),
        )
    out = g.agg(
        members=("member", "size"),
        success_rate=("success", "mean"),
        crash_rate=("crashed", "mean"),
        controller_failures=("controller_failure", "sum"),
        infeasible_members=("feasible", lambda s: int((~s).sum())),
        median_roll_rms_deg=("roll_rms_deg", "median"),
        median_pitch_rms_deg=("pitch_rms_deg", "median"),
        median_motor_activity=("motor_activity", "median"),
        **handling,
    )
    return out.reset_index()


def overshoot_read(frame: pd.DataFrame, manoeuvre: str, duration: float) -> pd.DataFrame:
    """The overshoot columns NaN where the flight does not show the steps' overshoot before its
    fault: no tilt steps (``hold``), or an onset before the roll step has peaked or after the
    pitch reversal (``hexajax.scenario.overshoot_readable``): not measured, rather than a 0 %
    that reads as perfect damping or a reversal counted against a 5° step."""
    from hexajax.scenario import overshoot_readable

    readable = (manoeuvre == "steps") & overshoot_readable(frame["onset_s"], duration)
    return frame.assign(**{c: frame[c].where(readable) for c in OVERSHOOT})


def write(out: Path, cfg, frame: pd.DataFrame, wall_s: float, peak_rss_mb: float) -> dict:
    out = Path(out)
    frame = overshoot_read(add_success(frame, cfg.success_rms_deg), cfg.manoeuvre, cfg.duration)
    io.write_table(frame, out / "results.parquet")
    table = summary(frame)
    io.write_table(table, out / "summary.csv")
    plotting.save(pair_heatmaps(frame, cfg.vehicle.n_rotors), out / "pair_heatmaps.png")
    plotting.save(success_vs_wind(frame), out / "success_vs_wind.png")
    alpha = error_vs_alpha(frame)
    if alpha is not None:  # no single F2 fault: no figure (not an empty axes)
        plotting.save(alpha, out / "error_vs_alpha.png")
    crashes = frame[frame["crashed"]]
    info: dict[str, Any] = dict(
        members=len(frame),
        wall_s=round(wall_s, 2),
        peak_rss_mb=round(peak_rss_mb),
        success_rate=float(frame["success"].mean()),
        crashes=len(crashes),
        controller_failures=int(crashes["feasible"].sum()),
        infeasible_crashes=int((~crashes["feasible"]).sum()),
        infeasible_members=int((~frame["feasible"]).sum()),
    )
    by_controller = frame.groupby(_flown_by(frame), sort=False).agg(
        success_rate=("success", "mean"),
        crashes=("crashed", "sum"),
        controller_failures=("controller_failure", "sum"),
    )
    info["by_controller"] = {
        c: {k: float(v) for k, v in row.items()} for c, row in by_controller.iterrows()
    }
    io.write_json(info, out / "summary.json")
    io.write_text(_report(cfg, frame, table, info, alpha is not None), out / "REPORT.md")
    return info


def _flown_by(frame: pd.DataFrame) -> pd.Series:
    """What flew each member: its controller, and its sensor preset when the sweep has several
    (e.g. "tdc (typical)")."""
    if frame["sensors"].nunique() == 1:
        return frame["controller"].rename("controller")
    return (frame["controller"] + " (" + frame["sensors"] + ")").rename("controller")


def fdi_table(frame: pd.DataFrame) -> pd.DataFrame:
    """Per controller with fault detection (hexajax.control.fdi), varied condition (sensors,
    turbulence, ...: ``figures.varied``) and fault class: the share of
    members whose first isolation was a faulty rotor, the median detection delay, the share of
    members with a false alarm and the dead or reversed rotors missed."""
    f = frame[frame["controller"].str.contains(r"\+fdi", regex=True)]
    if f.empty:
        return pd.DataFrame()
    g = f.assign(isolated=np.isfinite(f["fdi_delay_s"]), false_alarm=f["fdi_false_alarms"] > 0)
    return (
        g.groupby(["controller", *varied(f), "fault_class"], sort=False)
        .agg(
            members=("member", "size"),
            isolated=("isolated", "mean"),
            median_delay_s=(
                "fdi_delay_s",
                lambda s: float(np.median(s[np.isfinite(s)])) if np.isfinite(s).any() else np.nan,
            ),
            false_alarm_rate=("false_alarm", "mean"),
            missed=("fdi_missed", "sum"),
        )
        .reset_index()
    )


def _delay(seconds: float) -> str:
    return "—" if np.isnan(seconds) else f"{seconds:.3f}"


def _handling_lines(frame: pd.DataFrame, manoeuvre: str) -> list[str]:
    """REPORT.md's table of the fault-free overshoot per controller (``steps`` manoeuvre)."""
    if manoeuvre != "steps":
        return []
    if not frame[list(OVERSHOOT)].notna().any().any():
        return [
            "",
            "Fault-free handling: not read, no member's first fault starts between the roll "
            "step's peak and the pitch reversal (1.5 s to 0.55 × the flight; "
            "hexajax/scenario.py).",
        ]
    medians = frame.groupby(_flown_by(frame), sort=False)[list(OVERSHOOT)].median()
    return [
        "",
        "Fault-free handling: the median overshoot past the manoeuvre's +5° tilt steps before "
        "the fault, in each member's wind and sensing, in % of the step, over the members whose "
        "fault starts after the roll step's peak and before the pitch reversal (summary.csv: "
        "per condition).",
        "",
        "| controller | roll overshoot | pitch overshoot |",
        "|---|---:|---:|",
        *(f"| {c} | {r.iloc[0]:.1f} % | {r.iloc[1]:.1f} % |" for c, r in medians.iterrows()),
    ]


def _report(cfg, frame, table, info, alpha_figure=True) -> str:
    keys = varied(frame, exclude=("sensors",))  # the sensors are in the controller column
    by_class = frame.groupby([frame["fault_class"], _flown_by(frame), *keys], sort=False).agg(
        members=("member", "size"),
        success=("success", "mean"),
        crashes=("crashed", "sum"),
        controller_failures=("controller_failure", "sum"),
        infeasible=("feasible", lambda s: int((~s).sum())),
    )
    lines = [
        f"# Robustness sweep — preset `{cfg.preset}`",
        "",
        f"{info['members']} flights of {cfg.duration:g} s ({len(cfg.faults)} fault sets, "
        f"controllers {', '.join(c.name for c in cfg.controllers)}) in {info['wall_s']:.1f} s "
        f"(compile included; peak resident memory {info['peak_rss_mb']} MB). Success: no crash "
        f"and post-fault roll and pitch RMS < {cfg.success_rms_deg:g}° "
        f"(manoeuvre: {cfg.manoeuvre}).",
        "",
        f"Crashes: {info['crashes']}, of which **{info['controller_failures']} controller "
        f"failures** (hover was feasible: ACAI with yaw given up > 0) and "
        f"{info['infeasible_crashes']} in infeasible cases ({info['infeasible_members']} members "
        "are infeasible: no controller can hold them). Reversed rotors (F4) count as η = 0 for "
        "the index, which is optimistic: a fault-unaware allocator drives a reversed rotor harder.",
        "",
        "| fault class | controller | conditions | members | success rate | crashes | "
        "controller failures | infeasible members |",
        "|---|---|---|---:|---:|---:|---:|---:|",
    ]
    for (fc, c, *values), r in by_class.iterrows():
        condition = condition_label(keys, tuple(values)) or "—"
        lines.append(
            f"| {fc} | {c} | {condition} | {int(r['members'])} | {r['success']:.3f} | "
            f"{int(r['crashes'])} | {int(r['controller_failures'])} | "
            f"{int(r['infeasible'])} |"
        )
    lines += _handling_lines(frame, cfg.manoeuvre)
    detection = fdi_table(frame)
    if not detection.empty:
        lines += [
            "",
            "Fault detection and isolation (controllers with +fdi): isolated = the first "
            "isolation hit a faulty rotor; false alarms = members that isolated a healthy "
            "rotor; missed = dead or reversed rotors left working.",
            "",
            "| controller | conditions | fault class | members | isolated | "
            "median delay [s] | false-alarm rate | missed |",
            "|---|---|---|---:|---:|---:|---:|---:|",
        ]
        keys = [c for c in detection.columns if c in FACETS]
        for _, r in detection.iterrows():
            condition = condition_label(keys, tuple(r[k] for k in keys)) or "—"
            lines.append(
                f"| {r['controller']} | {condition} | {r['fault_class']} | "
                f"{int(r['members'])} | "
                f"{r['isolated']:.3f} | {_delay(r['median_delay_s'])} | "
                f"{r['false_alarm_rate']:.3f} | {int(r['missed'])} |"
            )
    lines += ["", "![pairs](pair_heatmaps.png)", "", "![wind](success_vs_wind.png)", ""]
    lines += ["![alpha](error_vs_alpha.png)", ""] if alpha_figure else []
    lines += [
        "Tables: `results.parquet` (one row per flight), `summary.csv` (by "
        f"{' × '.join(k.replace('_', ' ') for k in summary_keys(frame))}).",
        "",
    ]
    return "\n".join(lines)
