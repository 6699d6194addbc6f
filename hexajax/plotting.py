"""Paper-sized time-history figures (labelled axes with units, fault onsets marked).

No backend is chosen here: in a notebook the figures display inline; the CLI picks the
non-interactive Agg backend itself (``hexajax.cli.main``).
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from hexajax.metrics import RAD2DEG

STYLE = {"figure.dpi": 150, "font.size": 8, "axes.grid": True, "grid.alpha": 0.3,
         "lines.linewidth": 1.0, "legend.fontsize": 7}  # fmt: skip


def fault_onsets(faults, duration):
    onsets = np.asarray(faults.onset, float).ravel()
    return sorted(o for o in onsets if 0 < o < duration)


def _mark(ax, onsets):
    for o in onsets:
        ax.axvline(o, color="tab:red", linestyle=":", linewidth=0.8)


def _signals(traj):
    """(t [s], Euler angles [deg], commands [alt m, roll, pitch, yaw rad], body rates [rad/s])."""
    return (np.asarray(traj.t), np.asarray(traj.euler) * RAD2DEG, np.asarray(traj.command),
            np.asarray(traj.body_rates))  # fmt: skip


def _panel(ax, t, lines, label, onsets, legend=True):
    """Plot (signal, name) pairs, commands dashed, with fault onsets marked."""
    for k, (y, name) in enumerate(lines):
        ax.plot(t, y, label=name, color=f"C{k}", linestyle="--" if "command" in name else "-")
    ax.set_ylabel(label)
    if legend:
        ax.legend(loc="best", ncol=3)
    _mark(ax, onsets)


def time_history(traj, onsets, title=""):
    """Roll, pitch (with commands), altitude (with command) and body rates."""
    t, euler, cmd, rates = _signals(traj)
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(4, 1, figsize=(6.5, 7.0), sharex=True)
        panels = [
            (axes[0], [(euler[:, 0], "φ"), (cmd[:, 1] * RAD2DEG, "φ command")], "roll [deg]"),
            (axes[1], [(euler[:, 1], "θ"), (cmd[:, 2] * RAD2DEG, "θ command")], "pitch [deg]"),
            (axes[2], [(np.asarray(traj.position)[:, 2], "h"), (cmd[:, 0], "h command")],
             "altitude [m]"),
            (axes[3], [(rates[:, 0], "p"), (rates[:, 1], "q"), (rates[:, 2], "r")],
             "body rates [rad/s]"),
        ]  # fmt: skip
        for ax, lines, label in panels:
            _panel(ax, t, lines, label, onsets)
        axes[-1].set_xlabel("time [s]")
        if title:
            axes[0].set_title(title)
        fig.tight_layout()
    return fig


def rotor_speeds(traj, onsets, title=""):
    t = np.asarray(traj.t)
    speed = np.asarray(traj.rotor_speed)
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(6.5, 3.0))
        for i in range(speed.shape[1]):
            ax.plot(t, speed[:, i], label=f"rotor {i + 1}")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("rotor speed [rad/s]")
        ax.legend(ncol=6, loc="lower center")
        _mark(ax, onsets)
        if title:
            ax.set_title(title)
        fig.tight_layout()
    return fig


def wind_components(traj, title=""):
    t = np.asarray(traj.t)
    wind = np.asarray(traj.wind)
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(6.5, 3.0))
        for i, axis in enumerate("xyz"):
            ax.plot(t, wind[:, i], label=f"w_{axis}")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("wind velocity [m/s]")
        ax.legend(ncol=3)
        if title:
            ax.set_title(title)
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
                _panel(axes[row, col], t, lines, label, onsets, legend=len(lines) > 1)
        axes[3, 0].axis("off")
        axes[2, 0].xaxis.set_tick_params(labelbottom=True)
        axes[2, 0].set_xlabel("time [s]")
        axes[3, 1].set_xlabel("time [s]")
        axes[0, 0].set_title("longitudinal")
        axes[0, 1].set_title("lateral / directional")
        if title:
            fig.suptitle(title)
        fig.tight_layout()
    return fig
