"""Sweep figures, faceted by every axis the sweep varies: nothing is pooled across sensors,
turbulence, onsets, wind or vehicle scales (seeds are replicates and are pooled)."""

from __future__ import annotations

import textwrap

import numpy as np
import pandas as pd

from hexajax import plotting

plt = plotting.plt

# Condition axes of a sweep (results.parquet columns); "turbulence" is the named W20.
FACETS = ("sensors", "turbulence", "onset_s", "gust_m_s", "shear_w20", "mass_scale",
          "inertia_scale")  # fmt: skip
NAMES = {"onset_s": "onset {} s", "gust_m_s": "gust {} m/s", "shear_w20": "shear {} m/s",
         "mass_scale": "mass ×{}", "inertia_scale": "inertia ×{}"}  # fmt: skip
MARKERS = "osD^v<>pP*X"
LINESTYLES = ("-", "--", "-.", ":")


def varied(frame: pd.DataFrame, exclude=()) -> list[str]:
    """The condition axes with more than one value in ``frame``."""
    return [c for c in FACETS if c in frame and c not in exclude and frame[c].nunique() > 1]


def condition_label(keys, values) -> str:
    values = values if isinstance(values, tuple) else (values,)
    return ", ".join(NAMES.get(k, "{}").format(f"{v:g}" if isinstance(v, float) else v)
                     for k, v in zip(keys, values))  # fmt: skip


def _groups(frame: pd.DataFrame, keys: list[str]):
    """(label, sub-frame) per combination of ``keys`` (one unlabelled group without keys)."""
    if not keys:
        return [("", frame)]
    return [(condition_label(keys, v), f) for v, f in frame.groupby(keys, sort=False)]


def _wrap(text: str, width: int = 28) -> str:
    return "\n".join(textwrap.wrap(text, width)) or text


def _pair_matrix(f: pd.DataFrame, value: str, n: int):
    """(n, n) mean of ``value`` for F1 on rotor i (diagonal) and on rotors i and j (i < j)."""
    m = np.full((n, n), np.nan)
    single = f[f["fault_class"] == "1×F1"].groupby("rotor_a")[value].mean()
    for r, v in single.items():
        m[r - 1, r - 1] = v
    double = f[f["fault_class"] == "2×F1"].groupby(["rotor_a", "rotor_b"])[value].mean()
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
        fig, axes = plt.subplots(len(rows), len(controllers), squeeze=False, layout="constrained",
                                 figsize=(3.2 * len(controllers), 3.2 * len(rows)))  # fmt: skip
        for r, (condition, part) in enumerate(rows):
            for k, (ax, c) in enumerate(zip(axes[r], controllers)):
                m = _pair_matrix(part[part["controller"] == c], "success", n)
                im = ax.imshow(m, vmin=0, vmax=1, cmap="RdYlGn")
                for i, j in zip(*np.nonzero(~np.isnan(m))):
                    mark = "×\n" if feasible[i, j] < 1 else ""
                    ax.text(j, i, f"{mark}{m[i, j]:.2f}", ha="center", va="center", fontsize=6)
                ax.set_xticks(range(n), range(1, n + 1))
                ax.set_yticks(range(n), range(1, n + 1))
                if r == len(rows) - 1:  # outer labels only: inner ones collide with neighbours
                    ax.set_xlabel("failed rotor j")
                if k == 0:
                    ax.set_ylabel("failed rotor i")
                title = _wrap(c) + (f"\n{_wrap(condition, 36)}" if condition else "")
                ax.set_title(title, fontsize=7)
                ax.grid(False)
        fig.suptitle("success rate, single (diagonal) and double F1 faults; × infeasible")
        fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.8)
    return fig


def _lines(ax, frame, x: str, y: str, keys: list[str], how: str):
    """One line per combination of ``keys``, each with its own marker and line style, dodged
    sideways by a little so that equal values stay visible."""
    groups = _groups(frame, keys)
    span = float(np.ptp(frame[x].to_numpy(float))) or 1.0
    step = 0.012 * span if len(groups) > 1 else 0.0
    for k, (label, f) in enumerate(groups):
        r = f.groupby(x)[y].agg(how)
        dodge = (k - (len(groups) - 1) / 2) * step
        ax.plot(r.index + dodge, r.values, color=f"C{k % 10}", marker=MARKERS[k % len(MARKERS)],
                linestyle=LINESTYLES[k % len(LINESTYLES)], ms=4, label=label)  # fmt: skip
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5))
    if step:
        ax.text(0.0, -0.28, "points of different lines are shifted sideways a little to stay "
                "visible", transform=ax.transAxes, fontsize=6, color="0.4")  # fmt: skip


def success_vs_wind(frame: pd.DataFrame):
    """Success rate of the feasible members against W20, one line per controller and
    combination of the other varied conditions."""
    feasible = frame[frame["feasible"]]
    with plt.rc_context(plotting.STYLE):
        fig, ax = plt.subplots(figsize=(5.0, 3.2))
        keys = ["controller", *varied(feasible, exclude=("turbulence",))]
        _lines(ax, feasible.astype({"success": float}), "turbulence_w20", "success", keys, "mean")
        ax.set_xlabel("Dryden intensity W20 [m/s]")
        ax.set_ylabel("success rate (feasible cases)")
        ax.set_ylim(-0.02, 1.02)
        fig.tight_layout()
    return fig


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
        _lines(ax, f2, "alpha", "worst_rms_deg", ["controller", *varied(f2)], "median")
        ax.set_xlabel("remaining rotor effectiveness α (single F2 fault)")
        ax.set_ylabel("median post-fault RMS error [deg]")
        ax.set_yscale("log")
        fig.tight_layout()
    return fig
