"""A flight log in hexajax's frame and units, whatever wrote it.

Every reader (Crazyflie uSD, PX4 ULog, ArduPilot DataFlash, CSV) returns ``Streams``: each
signal at its own sample times, already in hexajax's body frame (x forward, y left, z up; a
PX4/ArduPilot FRD signal has y and z negated) and SI units, with a note for every unit the
reader had to assume. ``resample`` puts them on one uniform clock, and ``segments`` keeps the
airborne stretches, split at gaps.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from hexajax.errors import ConfigError

GAP_FACTOR = 5.0  # a gap is a step longer than this many median sample periods
MIN_SEGMENT_S = 1.0  # airborne stretches shorter than this are dropped
EDGE_S = 0.3  # cut from each end of an airborne stretch (ground contact, spin-up)
AIRBORNE_COMMAND = 0.1  # mean normalised command above which the vehicle may fly
MOTORS_OFF_S = 1.0  # commands below AIRBORNE_COMMAND for less than this: a drop, still flying


class LogError(ConfigError):
    """A log that cannot be identified from: one line naming the file and what is wrong."""


@dataclasses.dataclass(frozen=True)
class Stream:
    """One signal: times (m,) [s], strictly increasing, and values (m, k)."""

    t: np.ndarray
    values: np.ndarray

    @property
    def rate_hz(self) -> float:
        return float(1.0 / np.median(np.diff(self.t))) if self.t.size > 1 else 0.0


@dataclasses.dataclass(frozen=True)
class Streams:
    """What a reader found. ``command``: rotor commands normalised to 0 (idle) .. 1 (full);
    ``gyro`` [rad/s]; ``accel``: specific force [m/s²]; optional ``rpm`` (rotor speeds, rad/s),
    ``velocity`` (body frame, m/s) and ``airborne`` (1 where the log says so). ``geometry``:
    rotor (x, y) positions [m] and spin signs (+1: spins clockwise seen from above) where the log
    holds them; ``notes``: what was assumed (units, maps)."""

    name: str
    command: Stream
    gyro: Stream
    accel: Stream
    rpm: Stream | None = None
    velocity: Stream | None = None
    airborne: Stream | None = None
    positions: np.ndarray | None = None  # (n, 2) [m], body FLU
    spin_signs: np.ndarray | None = None  # (n,)
    notes: tuple[str, ...] = ()


@dataclasses.dataclass(frozen=True)
class Segment:
    """An airborne stretch on one uniform clock: ``t`` (m,) [s] and the signals at it."""

    log: str
    t: np.ndarray
    command: np.ndarray  # (m, n)
    gyro: np.ndarray  # (m, 3)
    accel: np.ndarray  # (m, 3)
    rpm: np.ndarray | None
    velocity: np.ndarray | None

    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0])

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])


def check_stream(name: str, what: str, t: np.ndarray, values: np.ndarray) -> Stream:
    """A stream with finite, strictly increasing times; the reader's one check."""
    t = np.asarray(t, float)
    values = np.asarray(values, float).reshape(t.size, -1)
    if t.size < 2:
        raise LogError(f"{name}: {what}: fewer than 2 samples")
    steps = np.diff(t)
    if not np.all(np.isfinite(t)) or np.any(steps <= 0):
        k = int(np.argmax(~(steps > 0))) if np.any(steps <= 0) else 0
        raise LogError(
            f"{name}: {what}: timestamps go backwards or repeat at sample {k + 1} "
            f"(t = {t[k]:.6f} s, then {t[k + 1]:.6f} s)"
        )
    good = np.all(np.isfinite(values), axis=1)
    return Stream(t[good], values[good])


def rate_hz(streams: Streams) -> float:
    """The rate the signals are identified at: the fastest of command, gyro and accelerometer,
    at most 1 kHz (the command is held between its samples, as an ESC holds it)."""
    return float(
        min(1000.0, max(s.rate_hz for s in (streams.command, streams.gyro, streams.accel)))
    )


def resample(stream: Stream, t: np.ndarray, hold: bool = False) -> np.ndarray:
    """``stream`` at times ``t``: linear interpolation, or the last sample (``hold``: commands,
    which are piecewise constant)."""
    if hold:
        i = np.clip(np.searchsorted(stream.t, t, side="right") - 1, 0, stream.t.size - 1)
        return stream.values[i]
    return np.stack([np.interp(t, stream.t, v) for v in stream.values.T], axis=-1)


def _gaps(streams: Streams, t: np.ndarray) -> np.ndarray:
    """True at samples of ``t`` that fall in a gap of any stream."""
    bad = np.zeros(t.size, bool)
    for s in (streams.command, streams.gyro, streams.accel, streams.rpm, streams.velocity):
        if s is None:
            continue
        step = np.diff(s.t)
        limit = GAP_FACTOR * np.median(step)
        for k in np.flatnonzero(step > limit):
            bad |= (t > s.t[k]) & (t < s.t[k + 1])
        bad |= (t < s.t[0]) | (t > s.t[-1])
    return bad


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index pairs of the True runs of ``mask``."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))


def _fill_short_gaps(mask: np.ndarray, longest: float) -> np.ndarray:
    """``mask`` with False runs shorter than ``longest`` samples between True runs set True (a
    thrust drop in flight is still flight)."""
    out = mask.copy()
    runs = _runs(mask)
    for (_, stop), (start, _) in zip(runs, runs[1:]):
        if start - stop < longest:
            out[stop:start] = True
    return out


def segments(streams: Streams, window: tuple[float, float] | None = None) -> list[Segment]:
    """The airborne stretches of a log on one uniform clock (``rate_hz``), split at gaps, each
    at least ``MIN_SEGMENT_S`` long after ``EDGE_S`` is cut from both ends. Airborne: the log's
    own land detector where it has one, else a mean command above ``AIRBORNE_COMMAND``; a
    specific force pointing down (the vehicle upside down, or falling onto its back) ends one; a
    drop of the commands shorter than ``MOTORS_OFF_S`` does not.
    ``window``: (start, end) [s] of the log to consider."""
    hz = rate_hz(streams)
    lo = max(s.t[0] for s in (streams.command, streams.gyro, streams.accel))
    hi = min(s.t[-1] for s in (streams.command, streams.gyro, streams.accel))
    if window is not None:
        if window[1] <= lo or window[0] >= hi:
            raise LogError(
                f"{streams.name}: the window {window[0]:g}..{window[1]:g} s is outside the "
                f"log's clock, which runs {lo:.1f}..{hi:.1f} s"
            )
        lo, hi = max(lo, window[0]), min(hi, window[1])
    if not hi - lo > 2 * EDGE_S + MIN_SEGMENT_S:
        raise LogError(
            f"{streams.name}: the log covers {max(hi - lo, 0.0):.2f} s of command, "
            f"gyro and accelerometer together; at least "
            f"{2 * EDGE_S + MIN_SEGMENT_S:.1f} s of flight are needed"
        )
    t = np.arange(lo, hi, 1.0 / hz)
    command = resample(streams.command, t, hold=True)
    accel = resample(streams.accel, t)
    if streams.airborne is not None:
        flying = resample(streams.airborne, t, hold=True)[:, 0] > 0.5
    else:
        flying = _fill_short_gaps(command.mean(axis=1) > AIRBORNE_COMMAND, MOTORS_OFF_S * hz)
    flying &= accel[:, 2] > 0.0  # upright enough to be flying, not lying on its back
    flying &= ~_gaps(streams, t)
    edge = int(round(EDGE_S * hz))
    out = []
    for start, stop in _runs(flying):
        start, stop = start + edge, stop - edge
        if (stop - start) / hz < MIN_SEGMENT_S:
            continue
        span = t[start:stop]
        optional = [
            None if s is None else resample(s, span) for s in (streams.rpm, streams.velocity)
        ]
        out.append(
            Segment(
                streams.name,
                span,
                command[start:stop],
                resample(streams.gyro, span),
                accel[start:stop],
                *optional,
            )
        )
    if not out:
        rule = (
            "the log's land detector"
            if streams.airborne is not None
            else f"a mean rotor command above {AIRBORNE_COMMAND:g}"
        )
        raise LogError(
            f"{streams.name}: no airborne segment of at least {MIN_SEGMENT_S:g} s "
            f"(airborne: {rule}, upright, no gap)"
        )
    return out
