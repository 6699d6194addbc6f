"""Paper-sized time-history figures (labelled axes with units, fault onsets marked).

No backend is chosen here: in a notebook the figures display inline; the CLI picks the
non-interactive Agg backend itself (``hexajax.cli.main``).
"""

from __future__ import annotations

from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.typing import RcKeyType

from hexajax.metrics import RAD2DEG

STYLE: dict[RcKeyType, Any] = {
    "figure.dpi": 150,
    "font.size": 8,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "lines.linewidth": 1.0,
    "legend.fontsize": 7,
}


def fault_onsets(faults, duration):
    onsets = np.asarray(faults.onset, float).ravel()
    return sorted(o for o in onsets if 0 < o < duration)


CRASH_SUFFIX = "(state frozen after)"


def crash_label(reason: str | None = None) -> str:
    """The crash marker's label, with the reason when known ("crash: tilt (state frozen after)")."""
    return f"crash: {reason} {CRASH_SUFFIX}" if reason else f"crash {CRASH_SUFFIX}"


def _is_crash(name: str) -> bool:
    return name.startswith("crash") and name.endswith(CRASH_SUFFIX)


def _fault_name(alpha, offset, reverse) -> str:
    if reverse:
        return "F4"
    if offset < 0:
        return "F3"
    return "F1" if alpha == 0 else f"F2 α={alpha:g}"


def _fault_rows(faults, duration):
    """(onset [s], rotor index, fault name) of every fault whose onset lies inside the flight."""
    cols = [
        np.atleast_1d(np.asarray(getattr(faults, k), float))
        for k in ("onset", "motor", "alpha", "offset", "reversed")
    ]
    return [
        (float(o), int(m), _fault_name(a, off, rev))
        for o, m, a, off, rev in zip(*cols)
        if 0 < o < duration
    ]


def isolated_rotors(metrics) -> list[int]:
    """The rotors (1-based) FDI had isolated by the end of the flight."""
    return [i + 1 for i in range(32) if int(metrics.fdi_rotors) >> i & 1]


def fdi_label(metrics) -> str:
    """The FDI marker's label. The metrics hold only the *first* isolation time and the final
    isolated set (the trajectory records no per-step isolation), so the marker names the first
    isolation and which rotor it was only when the final set has one rotor."""
    rotors = isolated_rotors(metrics)
    if len(rotors) == 1:
        return f"FDI: first isolation (r{rotors[0]})"
    if rotors:
        return "FDI: first isolation (one of " + ", ".join(f"r{r}" for r in rotors) + ")"
    return "FDI: first isolation"


def flight_events(faults, duration, metrics=None) -> list[tuple[float, str, str]]:
    """(time [s], label, colour) of every fault onset inside the flight (e.g. "F1 r3"), and with
    ``metrics`` the first FDI isolation (``fdi_label``) and the crash with its reason."""
    events = [(o, f"{name} r{m + 1}", "tab:red") for o, m, name in _fault_rows(faults, duration)]
    if metrics is not None:
        if np.isfinite(float(metrics.fdi_time_s)):
            events.append((float(metrics.fdi_time_s), fdi_label(metrics), "tab:purple"))
        if bool(metrics.crashed):
            from hexajax.io import crash_reason_name

            reason = crash_reason_name(metrics.crash_reason)
            events.append((float(metrics.crash_time_s), crash_label(reason), "black"))
    return sorted(events)


def flight_title(controller: str, sensors: str, thrust_to_weight: float, metrics=None) -> str:
    """The simulate figures' title: "tdc+fdi, typical sensors, T/W 3.00", with ``metrics`` a
    second line naming the rotors FDI had isolated by the end (their own times are not known)."""
    title = f"{controller}, {sensors} sensors, T/W {thrust_to_weight:.2f}"
    rotors = isolated_rotors(metrics) if metrics is not None else []
    if rotors:
        title += "\nFDI: isolated by the end: " + ", ".join(f"r{r}" for r in rotors)
    return title


def rotor_labels(n_rotors: int, faults=None, duration: float = np.inf) -> list[str]:
    """Legend label per rotor, faulted ones with their faults, e.g. "r2 (F1 @5 s)"."""
    notes: dict[int, list[str]] = {i: [] for i in range(n_rotors)}
    for onset, m, name in _fault_rows(faults, duration) if faults is not None else []:
        if 0 <= m < n_rotors:
            notes[m].append(f"{name} @{onset:g} s")
    return [
        f"r{i + 1}" + (f" ({', '.join(notes[i])})" if notes[i] else "") for i in range(n_rotors)
    ]


def _mark(ax, events, label=False):
    """Vertical lines at ``events``: onset times [s] or ``flight_events`` tuples (labelled above
    the axes when ``label``; labels of events close in time stack instead of overlapping). The
    span after a crash is shaded: the flat traces there are the frozen state, not a flight."""
    events = [e if isinstance(e, tuple) else (float(e), "", "tab:red") for e in events]
    for k, (t, name, color) in enumerate(events):
        ax.axvline(t, color=color, linestyle=":", linewidth=0.8)
        if _is_crash(name):
            ax.axvspan(t, ax.dataLim.x1, color="0.6", alpha=0.25, linewidth=0, zorder=0)
        if label and name:
            ax.annotate(
                name,
                (t, 1.0),
                xycoords=("data", "axes fraction"),
                xytext=(2, 2 + 8 * (k % 3)),
                textcoords="offset points",
                fontsize=6,
                color=color,
                va="bottom",
            )


def _signals(traj):
    """(t [s], Euler angles [deg], commands [alt m, roll, pitch, yaw rad], body rates [rad/s])."""
    return (
        np.asarray(traj.t),
        np.asarray(traj.euler) * RAD2DEG,
        np.asarray(traj.command),
        np.asarray(traj.body_rates),
    )


def _panel(ax, t, lines, label, onsets, legend=True, top=False):
    """Plot (signal, name) pairs, commands dashed, with fault onsets marked (labelled on the
    ``top`` panel)."""
    for k, (y, name) in enumerate(lines):
        ax.plot(t, y, label=name, color=f"C{k}", linestyle="--" if "command" in name else "-")
    ax.set_ylabel(label)
    if legend:
        ax.legend(loc="best", ncol=3)
    _mark(ax, onsets, label=top)


def time_history(traj, onsets, title=""):
    """Roll, pitch (with commands), altitude (with command) and body rates; ``onsets``: times
    [s] or ``flight_events``."""
    t, euler, cmd, rates = _signals(traj)
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(4, 1, figsize=(6.5, 7.0), sharex=True)
        panels = [
            (axes[0], [(euler[:, 0], "φ"), (cmd[:, 1] * RAD2DEG, "φ command")], "roll [deg]"),
            (axes[1], [(euler[:, 1], "θ"), (cmd[:, 2] * RAD2DEG, "θ command")], "pitch [deg]"),
            (
                axes[2],
                [(np.asarray(traj.position)[:, 2], "h"), (cmd[:, 0], "h command")],
                "altitude [m]",
            ),
            (
                axes[3],
                [(rates[:, 0], "p"), (rates[:, 1], "q"), (rates[:, 2], "r")],
                "body rates [rad/s]",
            ),
        ]
        for k, (ax, lines, label) in enumerate(panels):
            _panel(ax, t, lines, label, onsets, top=k == 0)
        axes[-1].set_xlabel("time [s]")
        if title:
            fig.suptitle(title)
        fig.tight_layout()
    return fig


ROTOR_STYLES = ("-", "--", "-.", ":")
ROTOR_MARKERS = "osD^vP*X"


def rotor_speeds(traj, onsets, title="", faults=None, duration=np.inf):
    """Every rotor's speed, each with its own colour, line style and marker (dead rotors run on
    top of each other near 0); faulted rotors carry their faults in the legend (``faults``: the
    scenario's), which sits outside the axes, where it hides no rotor."""
    t = np.asarray(traj.t)
    speed = np.asarray(traj.rotor_speed)
    labels = rotor_labels(speed.shape[1], faults, duration)
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(6.5, 3.0))
        for i in range(speed.shape[1]):
            # staggered marker positions: coinciding traces still show every marker
            every = (i * max(len(t) // 60, 1) // speed.shape[1], max(len(t) // 10, 1))
            ax.plot(
                t,
                speed[:, i],
                label=labels[i],
                color=f"C{i % 10}",
                linestyle=ROTOR_STYLES[i % len(ROTOR_STYLES)],
                marker=ROTOR_MARKERS[i % len(ROTOR_MARKERS)],
                markevery=every,
                ms=3.5,
                markerfacecolor="none",
            )
        ax.set_xlabel("time [s]")
        ax.set_ylabel("rotor speed [rad/s]")
        ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5))
        _mark(ax, onsets, label=True)
        if title:
            fig.suptitle(title)
        fig.tight_layout()
    return fig


def wind_components(traj, title="", onsets=()):
    """The inertial wind's x, y, z components (z up), with ``onsets`` (times [s] or
    ``flight_events``) marked and the span after a crash shaded."""
    t = np.asarray(traj.t)
    wind = np.asarray(traj.wind)
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(6.5, 3.0))
        for i, axis in enumerate("xyz"):
            ax.plot(t, wind[:, i], label=f"w_{axis} (inertial {axis})", linestyle=ROTOR_STYLES[i])
        ax.set_xlabel("time [s]")
        ax.set_ylabel("wind velocity, inertial frame [m/s]")
        ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5))  # outside: hides no trace
        _mark(ax, onsets, label=True)
        if title:
            fig.suptitle(title)
        fig.tight_layout()
    return fig


def save(fig, path):
    """Save (atomically, format from the suffix) and close the figure."""
    from hexajax.io import replace_atomically

    replace_atomically(path, lambda tmp: fig.savefig(tmp, bbox_inches="tight"))
    plt.close(fig)


def paper_states(traj, onsets, title=""):
    """Figs. 10–13 layout: longitudinal (q, θ, h) left, lateral/directional (p, φ, r, ψ) right."""
    t, euler, cmd, rates = _signals(traj)
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(4, 2, figsize=(7.0, 7.0), sharex=True)
        left = [
            ([(rates[:, 1], "q")], "q [rad/s]"),
            ([(euler[:, 1], "θ"), (cmd[:, 2] * RAD2DEG, "θ command")], "θ [deg]"),
            ([(np.asarray(traj.position)[:, 2], "h"), (cmd[:, 0], "h command")], "h [m]"),
        ]
        right = [
            ([(rates[:, 0], "p")], "p [rad/s]"),
            ([(euler[:, 0], "φ"), (cmd[:, 1] * RAD2DEG, "φ command")], "φ [deg]"),
            ([(rates[:, 2], "r")], "r [rad/s]"),
            ([(np.degrees(np.unwrap(np.radians(euler[:, 2]))), "ψ")], "ψ (unwrapped) [deg]"),
        ]
        for col, panels in ((0, left), (1, right)):
            for row, (lines, label) in enumerate(panels):
                _panel(axes[row, col], t, lines, label, onsets, legend=len(lines) > 1, top=row == 0)
        axes[3, 0].axis("off")
        axes[2, 0].xaxis.set_tick_params(labelbottom=True)
        axes[2, 0].set_xlabel("time [s]")
        axes[3, 1].set_xlabel("time [s]")
        axes[0, 0].set_title("longitudinal", pad=24)
        axes[0, 1].set_title("lateral / directional", pad=24)
        if title:
            fig.suptitle(title)
        fig.tight_layout()
    return fig
