"""Handling qualities of an attitude loop, read off one step response: 10–90 % rise time,
overshoot, 5 % settling time and the closed-loop bandwidth.

The bandwidth is the −3 dB frequency of the closed loop (command → attitude), computed from the
step response itself: the response's increments are the sampled impulse response, whose Fourier
sum is the loop's frequency response H(jω); the bandwidth is the first ω where |H(jω)/H(0)| falls
below 1/√2. It needs a response that has settled before the record ends (else None). For a
second-order loop it gives ω_n √(1 − 2ζ² + √(4ζ⁴ − 4ζ² + 2)) (tests/test_handling.py), and it
is what a pilot feels as a soft or a crisp loop: a tune that buys post-fault tracking by
softening the fault-free loop shows here first.

The flight keeps its sensors' latency, gyro filter and attitude estimator but none of their
noise, biases or vibration (``quiet``): one noisy flight read the same PX4 gains' pitch rise as
0.13 s or 2.48 s and their overshoot as 2 % or 9 % from one key to the next, enough to flag a
loop as soft or ringing that is neither. Handling qualities are the loop's deterministic
response; what noise adds is the sensing floor (experiments/sensing_floor.py).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import numpy as np

from hexajax.rollout import simulate
from hexajax.scenario import CommandSchedule, Scenario
from hexajax.sensors import RANDOM_FIELDS
from hexajax.wind import Wind

STEP_DEG = 5.0  # the handling flight: +5° roll and pitch at STEP_AT_S, no fault, calm air
STEP_AT_S = 0.5
# Long enough for the paper's slow TDC gains to settle (5 % in ≈ 4 s) a second before the end.
DURATION_S = 6.0
AXES = ("roll", "pitch")
NOTE = "+5° roll and pitch steps in hover, no fault, calm air"
QUIET = "without noise or biases"  # what a report says of the handling flight's sensors
SETTLING_BAND = 0.05  # settled: within 5 % of the change from then on
SETTLED_TAIL_S = 1.0  # the final value: the mean of the record's last second
HALF_POWER = 1.0 / np.sqrt(2.0)


def _crossing(t, y, level):
    """First time y crosses ``level`` upwards (linear interpolation); None if it never does."""
    above = np.flatnonzero(y >= level)
    if not len(above):
        return None
    k = above[0]
    if k == 0:
        return float(t[0])
    return float(t[k - 1] + (level - y[k - 1]) / (y[k] - y[k - 1]) * (t[k] - t[k - 1]))


def bandwidth(t, y, step_at: float) -> float | None:
    """The −3 dB frequency [rad/s] of the loop whose step response (at ``step_at``) is y(t),
    sampled uniformly; None when |H| never falls to 1/√2 below half the Nyquist frequency."""
    after = t >= step_at
    ts, ys = t[after], y[after]
    dt = ts[1] - ts[0]
    h = np.diff(np.concatenate([[y[~after][-1] if (~after).any() else ys[0]], ys]))
    centres = ts - 0.5 * dt - step_at
    omegas = np.geomspace(0.05, 0.5 * np.pi / dt, 2000)
    response = np.abs(np.exp(-1j * np.outer(omegas, centres)) @ h)
    dc = abs(h.sum())
    below = np.flatnonzero(response < HALF_POWER * dc)
    if not len(below) or below[0] == 0:
        return None
    k = below[0]  # interpolate in log ω between the grid points around the crossing
    r0, r1 = response[k - 1] / dc, response[k] / dc
    w = np.log(omegas[k - 1]) + (r0 - HALF_POWER) / (r0 - r1) * np.log(omegas[k] / omegas[k - 1])
    return float(np.exp(w))


def step_metrics(t, y, step_at: float, command: float | None = None) -> dict:
    """Rise time (10–90 % of the change) [s], overshoot [% of the change], 5 % settling time [s]
    after ``step_at``, the change itself (final minus initial value) and the bandwidth [rad/s]
    of a step response y(t) (any unit, uniform samples). Settling and bandwidth are None when
    the response has not settled a second before the record ends; rise time and overshoot are
    then read against ``command`` (the step commanded, where given), not against a tail that
    is still moving. Times are None when the response never gets there; all is None for a
    response that is not finite."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    if not np.isfinite(y).all():
        return dict.fromkeys(("change", "rise_s", "overshoot_pct", "settling_s", "bandwidth_rad_s"))
    before = t < step_at
    initial = float(np.mean(y[before])) if before.any() else float(y[0])
    final = float(np.mean(y[t >= t[-1] - SETTLED_TAIL_S]))
    change = final - initial
    after = t >= step_at
    ts = t[after]

    def normalised(scale):
        return (y[after] - initial) / scale if scale else np.zeros(after.sum())

    outside = np.abs(normalised(change) - 1.0) > SETTLING_BAND
    settle = float(ts[outside][-1] + (ts[1] - ts[0]) - step_at) if outside.any() else 0.0
    settled = bool(change) and settle < ts[-1] - SETTLED_TAIL_S - step_at
    ys = normalised(change if settled or command is None else command)
    t10, t90 = _crossing(ts, ys, 0.1), _crossing(ts, ys, 0.9)
    return dict(
        change=change,
        rise_s=None if t10 is None or t90 is None else t90 - t10,
        overshoot_pct=max(0.0, float(ys.max() - 1.0) * 100.0) if ys.any() else 0.0,
        settling_s=settle if settled else None,
        bandwidth_rad_s=bandwidth(t, y, step_at) if settled else None,
    )


def quiet(sensors):
    """``sensors`` (None: the true state) without noise, biases or vibration: their latency,
    gyro filter and estimator kept, every leaf's shape and type too (no recompile)."""
    if sensors is None:
        return None
    # x * 0.0 keeps a float a (weakly typed) float and an array's dtype and shape.
    zeros = {f: getattr(sensors, f) * 0.0 for f in RANDOM_FIELDS}
    return dataclasses.replace(sensors, **zeros)


def step_scenario(template):
    """``template`` (a Scenario: its vehicle state, sensors and dt) flying the handling steps
    for at least DURATION_S: its command schedule's shape kept (a compiled rollout of that
    duration is reused), faults never arriving, calm air, quiet sensors."""
    if template.duration < DURATION_S:
        edges = np.asarray(template.window_edges, float).copy()
        edges[-1] = DURATION_S
        template = dataclasses.replace(template, duration=DURATION_S, window_edges=edges)
    k = len(template.commands.times)
    values = np.zeros((k, 4))
    values[:, 0] = float(np.asarray(template.commands.values)[0][0])
    values[1:, 1:3] = math.radians(STEP_DEG)
    times = np.concatenate([[0.0, STEP_AT_S], np.full(k - 2, 2 * template.duration)])
    return dataclasses.replace(
        template,
        commands=dataclasses.replace(template.commands, times=times, values=values),
        faults=dataclasses.replace(
            template.faults, onset=np.full_like(np.asarray(template.faults.onset), np.inf)
        ),
        wind=_like(Wind.calm(), template.wind),
        sensors=quiet(template.sensors),
    )


def _like(tree, template):
    """``tree``'s values with the leaf shapes and types of ``template``: Python floats are weakly
    typed in JAX and would recompile the rollout that the template's scenario compiled."""
    return jax.tree.map(
        lambda value, like: np.full(np.shape(like), value, np.asarray(like).dtype), tree, template
    )


def measure(traj) -> dict:
    """{axis: report row} of a recorded ``step_scenario`` flight: the attitude the controller
    reads (its estimate), the loop it closes. Without noise and biases (``quiet``) the estimate
    still lags the truth by the estimator's own dynamics, which the loop flies through."""
    t, euler = np.asarray(traj.t), np.degrees(np.asarray(traj.euler_read))
    crashed = traj.metrics is not None and bool(traj.metrics.crashed)
    return {
        axis: report_row(step_metrics(t, euler[:, i], STEP_AT_S, STEP_DEG), crashed)
        for i, axis in enumerate(AXES)
    }


def labelled(rows: dict, sensors: str) -> dict:
    """A handling flight's {axis: row} with what it flew: the sensor preset, quiet."""
    return rows | {"sensors": sensors, "sensor_noise": False}


def report_row(m: dict, crashed: bool = False) -> dict:
    """step_metrics rounded for a report, the bandwidth in Hz too (all None after a crash)."""

    def r(x, digits):
        return None if crashed or x is None else round(float(x), digits)

    bw = m["bandwidth_rad_s"]
    return dict(
        final_deg=r(m["change"], 3),
        rise_s=r(m["rise_s"], 3),
        overshoot_pct=r(m["overshoot_pct"], 2),
        settling_s=r(m["settling_s"], 3),
        bandwidth_rad_s=r(bw, 2),
        bandwidth_hz=r(None if bw is None else bw / (2 * math.pi), 3),
    )


def fly(vehicle, controller, *, key, sensors=None, dt: float = 0.01):
    """The handling flight of ``controller`` on ``vehicle`` from hover at 10 m; {axis: row}."""
    hover = Scenario.hover(vehicle, duration=DURATION_S, dt=dt, sensors=sensors)
    hover = dataclasses.replace(
        hover, commands=CommandSchedule(np.zeros(2), np.tile(hover.commands.values[:1], (2, 1)))
    )
    return measure(simulate(vehicle, controller, step_scenario(hover), key, decimation=2))


def table(flights: dict) -> list[str]:
    """Markdown table lines of {gains label: {axis: report_row}} (— : not settled)."""

    def cell(x, fmt):
        return "—" if x is None else format(x, fmt)

    lines = [
        "| gains | axis | rise 10–90 % [s] | overshoot [%] | settling 5 % [s] | "
        "bandwidth [rad/s] | bandwidth [Hz] | final [deg] |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for label, rows in flights.items():
        for axis in AXES:
            m = rows[axis]
            lines.append(
                f"| {label} | {axis} | {cell(m['rise_s'], '.3f')} | "
                f"{cell(m['overshoot_pct'], '.1f')} | {cell(m['settling_s'], '.2f')} | "
                f"{cell(m['bandwidth_rad_s'], '.1f')} | {cell(m['bandwidth_hz'], '.2f')} | "
                f"{cell(m['final_deg'], '.2f')} |"
            )
    return lines
