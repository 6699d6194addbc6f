"""Sweep figures, faceted by every axis the sweep varies: nothing is pooled across sensors,
turbulence, onsets, wind or vehicle scales (seeds are replicates and are pooled)."""

from __future__ import annotations

import textwrap

import numpy as np
import pandas as pd
from matplotlib.ticker import FuncFormatter, NullFormatter

from hexajax import plotting

plt = plotting.plt

# Condition axes of a sweep (results.parquet columns); "turbulence" is the named W20.
FACETS = (
    "sensors",
    "turbulence",
    "onset_s",
    "gust_m_s",
    "shear_w20",
    "mass_scale",
    "inertia_scale",
    "thrust_scale",
    "motor_lag_scale",
)
NAMES = {
    "onset_s": "onset {} s",
    "gust_m_s": "gust {} m/s",
    "shear_w20": "shear {} m/s",
    "mass_scale": "mass ×{}",
    "inertia_scale": "inertia ×{}",
    "thrust_scale": "thrust ×{}",
    "motor_lag_scale": "motor lag ×{}",
}
MARKERS = "osD^v<>pP*X"
LINESTYLES = ("-", "--", "-.", ":")


def varied(frame: pd.DataFrame, exclude=()) -> list[str]:
    """The condition axes with more than one value in ``frame``."""
    return [c for c in FACETS if c in frame and c not in exclude and frame[c].nunique() > 1]


def condition_label(keys, values) -> str:
    values = values if isinstance(values, tuple) else (values,)
    return ", ".join(
        NAMES.get(k, "{}").format(f"{v:g}" if isinstance(v, float) else v)
        for k, v in zip(keys, values)
    )


def _groups(frame: pd.DataFrame, keys: list[str]):
    """(label, sub-frame) per combination of ``keys`` (one unlabelled group without keys)."""
    if not keys:
        return [("", frame)]
    return [(condition_label(keys, v), f) for v, f in frame.groupby(keys, sort=False)]


def _wrap(text: str, width: int = 28) -> str:
    return "\n".join(textwrap.wrap(text, width)) or text


def _pair_matrix(f: pd.DataFrame, value: str, n: int, how: str = "mean"):
    """(n, n) ``how`` ("mean", "size") of ``value`` for F1 on rotor i (diagonal) and on rotors
    i and j (i < j)."""
    m = np.full((n, n), np.nan)
    single = f[f["fault_class"] == "1×F1"].groupby("rotor_a")[value].agg(how)
    for r, v in single.items():
        m[r - 1, r - 1] = v
    double = f[f["fault_class"] == "2×F1"].groupby(["rotor_a", "rotor_b"])[value].agg(how)
    for (a, b), v in double.items():
        i, j = sorted((a - 1, b - 1))
        m[i, j] = v
    return m


def pair_heatmaps(frame: pd.DataFrame, n_rotors: int | None = None):
    """Success rate for every failed rotor (diagonal) and pair of failed rotors: one column per
    controller, one row per combination of the varied conditions; × marks pairs where hover is
    infeasible (ACAI ≤ 0 with yaw given up). ``n_rotors``: the vehicle's (default: the highest
    rotor that failed in the table)."""
    controllers = list(dict.fromkeys(frame["controller"]))
    n = n_rotors or max(int(frame[["rotor_a", "rotor_b"]].to_numpy().max()), 1)
    feasible = _pair_matrix(frame.assign(feasible=frame["feasible"].astype(float)), "feasible", n)
    rows = _groups(frame, varied(frame))
    with plt.rc_context(plotting.STYLE):
        fig, axes = plt.subplots(
            len(rows),
            len(controllers),
            squeeze=False,
            layout="constrained",
            figsize=(3.2 * len(controllers), 3.2 * len(rows)),
        )
        for r, (condition, part) in enumerate(rows):
            for k, (ax, c) in enumerate(zip(axes[r], controllers)):
                mine = part[part["controller"] == c]
                m = _pair_matrix(mine, "success", n)
                count = _pair_matrix(mine, "success", n, "size")
                im = ax.imshow(m, vmin=0, vmax=1, cmap="RdYlGn")
                for i, j in zip(*np.nonzero(~np.isnan(m))):
                    ax.text(
                        j,
                        i,
                        f"{m[i, j]:.2f}\nn={count[i, j]:.0f}",
                        ha="center",
                        va="center",
                        fontsize=5,
                        linespacing=1.1,
                    )
                    if feasible[i, j] < 1:  # in the cell's corner, clear of the numbers
                        ax.text(
                            j + 0.45,
                            i - 0.45,
                            "×",
                            ha="right",
                            va="top",
                            fontsize=7,
                            fontweight="bold",
                        )
                ax.set_xticks(range(n), range(1, n + 1))
                ax.set_yticks(range(n), range(1, n + 1))
                if r == len(rows) - 1:  # outer labels only: inner ones collide with neighbours
                    ax.set_xlabel("failed rotor j")
                if k == 0:
                    ax.set_ylabel("failed rotor i")
                title = _wrap(c) + (f"\n{_wrap(condition, 36)}" if condition else "")
                ax.set_title(title, fontsize=7)
                ax.grid(False)
        fig.suptitle(
            "success rate (n: members), single (diagonal) and double F1 faults; "
            "× (corner): hover infeasible"
        )
        fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.8)
    return fig


def dodge(xs, n_groups: int, share: float = 0.3) -> tuple[float, bool]:
    """(sideways step between neighbouring lines, categorical x?) for ``n_groups`` lines over
    the x values ``xs``: all lines together spread over ``share`` of the smallest spacing of
    distinct x values, so that no shifted point comes near another x value. With one distinct x
    value there is no spacing: the axis becomes categorical (one slot of width 1, the lines
    spread over ``2 * share`` of it)."""
    values = np.unique(np.asarray(xs, float))
    if n_groups < 2:
        return 0.0, len(values) == 1
    if len(values) == 1:
        return 2 * share / (n_groups - 1), True
    return share * float(np.min(np.diff(values))) / (n_groups - 1), False


def _lines(ax, frame, x: str, y: str, keys: list[str], how: str, legend=True) -> str:
    """One line per combination of ``keys``, each with its own marker and line style, dodged
    sideways (``dodge``) so that equal values stay visible without looking like other x
    values; returns the note that says so ("" without a dodge)."""
    groups = _groups(frame, keys)
    step, categorical = dodge(frame[x], len(groups))
    for k, (label, f) in enumerate(groups):
        r = f.groupby(x)[y].agg(how)
        shift = (k - (len(groups) - 1) / 2) * step
        where = np.zeros(len(r)) if categorical else r.index.to_numpy(float)
        ax.plot(
            where + shift,
            r.values,
            color=f"C{k % 10}",
            marker=MARKERS[k % len(MARKERS)],
            linestyle=LINESTYLES[k % len(LINESTYLES)],
            ms=4,
            label=label,
        )
    if categorical:
        value = float(frame[x].iloc[0])
        ax.set_xticks([0.0], [f"{value:g}"])
        ax.set_xlim(-0.5, 0.5)
    if legend:
        ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5))
    if not step:
        return ""
    if categorical:
        return "points side by side share the one x value"
    return "points of different lines are shifted sideways a little to stay visible"


def _note(fig, text: str) -> None:
    """A grey note under the figure (e.g. what the sideways dodge means)."""
    if text:
        fig.text(0.01, 0.0, text, fontsize=6, color="0.4", va="top")


def fault_group(fault_class: str) -> str:
    """The fault group ("no fault", "single fault", "double fault", ...) of a fault class
    ("none", "1×F2", "1×F1+1×F2")."""
    count = _fault_count(fault_class)
    return {0: "no fault", 1: "single fault", 2: "double fault"}.get(count, f"{count} faults")


def _fault_count(fault_class: str) -> int:
    if fault_class == "none":
        return 0
    return sum(int(part.split("×", 1)[0]) for part in fault_class.split("+"))


def success_vs_wind(frame: pd.DataFrame):
    """Success rate of the feasible members against W20, one panel per fault class (no fault,
    single, double faults are never pooled), one line per controller and combination of the
    other varied conditions."""
    feasible = frame[frame["feasible"]].astype({"success": float})
    classes = list(dict.fromkeys(sorted(feasible["fault_class"], key=_class_order)))
    keys = ["controller", *varied(feasible, exclude=("turbulence",))]
    with plt.rc_context(plotting.STYLE):
        fig, axes = plt.subplots(
            1,
            max(len(classes), 1),
            squeeze=False,
            sharey=True,
            figsize=(2.6 * max(len(classes), 1) + 1.8, 3.2),
        )
        for k, (ax, fc) in enumerate(zip(axes[0], classes)):
            part = feasible[feasible["fault_class"] == fc]
            note = _lines(
                ax, part, "turbulence_w20", "success", keys, "mean", legend=k == len(classes) - 1
            )
            ax.set_title(f"{fault_group(fc)}: {fc}" if fc != "none" else "no fault", fontsize=7)
            ax.set_xlabel("Dryden intensity W20 [m/s]")
            ax.set_ylim(-0.02, 1.02)
        axes[0, 0].set_ylabel("success rate (feasible cases)")
        fig.suptitle("success rate against turbulence, by fault class")
        fig.tight_layout()
        _note(fig, note if classes else "")
    return fig


def _class_order(fault_class: str):
    return (_fault_count(fault_class), fault_class)


def error_vs_alpha(frame: pd.DataFrame):
    """Median post-fault attitude RMS (worse axis) of single F2 faults vs degradation α, one line
    per controller and varied condition; None when the sweep has no single F2 fault."""
    f2 = frame[frame["fault_class"] == "1×F2"]
    f2 = f2.assign(worst_rms_deg=np.maximum(f2["roll_rms_deg"], f2["pitch_rms_deg"]))
    f2 = f2[np.isfinite(f2["worst_rms_deg"])]
    if f2.empty:
        return None
    with plt.rc_context(plotting.STYLE):
        fig, ax = plt.subplots(figsize=(5.0, 3.2))
        note = _lines(ax, f2, "alpha", "worst_rms_deg", ["controller", *varied(f2)], "median")
        ax.set_xlabel("remaining rotor effectiveness α (single F2 fault)")
        ax.set_ylabel("median post-fault attitude RMS\n(worse of roll, pitch) [deg]")
        ax.set_title("attitude error against the degradation α, single F2 faults")
        ax.set_yscale("log")
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_minor_formatter(NullFormatter())
        fig.tight_layout()
        _note(fig, note)
    return fig
