"""Identification data: airborne segments on one clock, the fit/held-out split, the measured
angular acceleration, and the windows the output-error fit predicts.

Split: each segment is cut into blocks of ``BLOCK_S``; every ``HOLDOUT_EVERY``-th block (from
the third on) is held out and never fitted, so that fitted and held-out data share the flight's
conditions but not a sample. Windows are ``WINDOW_S`` long, inside fitted blocks, each with
``PREROLL_S`` of commands before it to start the motors from.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
from scipy import signal

from hexajax.logs import LogError, Segment

BLOCK_S = 2.0
HOLDOUT_EVERY = 5
WINDOW_S = 0.25
PREROLL_S = 0.15
CUTOFF_HZ = 30.0  # zero-phase low-pass of the measured signals (vibration off, no lag)


@dataclasses.dataclass(frozen=True)
class Prepared:
    """One segment with its derived signals and split. ``held`` (m,): True on held-out samples;
    ``gyro_f``, ``accel_f``: low-passed; ``omega_dot``: derivative of ``gyro_f``."""

    segment: Segment
    held: np.ndarray
    gyro_f: np.ndarray
    accel_f: np.ndarray
    omega_dot: np.ndarray


def lowpass(x: np.ndarray, dt: float) -> np.ndarray:
    """Zero-phase 2nd-order Butterworth at ``cutoff_hz(dt)`` along axis 0."""
    b, a = signal.butter(2, cutoff_hz(dt) * 2.0 * dt)
    return signal.filtfilt(b, a, x, axis=0)


def cutoff_hz(dt: float) -> float:
    return min(CUTOFF_HZ, 0.2 / dt)


def prepare(segments: list[Segment]) -> list[Prepared]:
    dts = {round(s.dt, 9) for s in segments}
    if len(dts) > 1:
        raise LogError(
            "identify: the logs are sampled at different rates "
            f"({', '.join(f'{1 / d:.0f} Hz' for d in sorted(dts))}); give logs of one rate"
        )
    out = []
    for s in segments:
        block = np.floor((s.t - s.t[0]) / BLOCK_S).astype(int)
        held = block % HOLDOUT_EVERY == 2
        gyro_f = lowpass(s.gyro, s.dt)
        out.append(
            Prepared(s, held, gyro_f, lowpass(s.accel, s.dt), np.gradient(gyro_f, s.dt, axis=0))
        )
    return out


def window_starts(p: Prepared, held: bool, length: int, preroll: int) -> list[int]:
    """First samples of consecutive windows lying wholly in fitted (or held-out) samples."""
    mask = p.held if held else ~p.held
    starts, k, m = [], preroll, mask.size
    while k + length <= m:
        if mask[k : k + length].all():
            starts.append(k)
            k += length
        else:
            k += 1
    return starts


@dataclasses.dataclass(frozen=True)
class Windows:
    """Stacked windows: command (w, P + L, n); gyro, its derivative and accel (w, L, 3)
    measured (low-passed); velocity (w, L, 3), rpm (w, L, n) or None."""

    command: np.ndarray
    gyro: np.ndarray
    omega_dot: np.ndarray
    accel: np.ndarray
    velocity: np.ndarray
    rpm: np.ndarray | None

    @property
    def count(self) -> int:
        return self.command.shape[0]


jax.tree_util.register_dataclass(
    Windows,
    data_fields=["command", "gyro", "omega_dot", "accel", "velocity", "rpm"],
    meta_fields=[],
)


def windows(prepared: list[Prepared], held: bool, dt: float) -> Windows:
    length, preroll = int(round(WINDOW_S / dt)), int(round(PREROLL_S / dt))
    names = ("command", "gyro", "omega_dot", "accel", "velocity")
    parts: dict[str, list[np.ndarray]] = {k: [] for k in (*names, "rpm")}
    for p in prepared:
        s = p.segment
        for k in window_starts(p, held, length, preroll):
            span = slice(k, k + length)
            parts["command"].append(s.command[k - preroll : k + length])
            parts["gyro"].append(p.gyro_f[span])
            parts["omega_dot"].append(p.omega_dot[span])
            parts["accel"].append(p.accel_f[span])
            vel = s.velocity[span] if s.velocity is not None else np.zeros((length, 3))
            parts["velocity"].append(vel)
            if s.rpm is not None:
                parts["rpm"].append(s.rpm[span])
    if not parts["command"]:
        raise LogError(
            f"identify: no {'held-out' if held else 'fitting'} window of "
            f"{WINDOW_S:g} s: the airborne segments are too short"
        )
    rpm = np.stack(parts["rpm"]) if len(parts["rpm"]) == len(parts["command"]) else None
    return Windows(**{k: np.stack(parts[k]) for k in names}, rpm=rpm)
