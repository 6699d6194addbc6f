"""Flight metrics accumulated inside the scan, so ensembles need not store trajectories.

Intervals: index 0 is the whole flight [0, duration]; indices 1..W are the scenario's windows
[e_j, e_{j+1}). Tracking errors are command minus Euler angle (raw command, not pre-filtered).
Recovery in an interval: the first time after its start from which roll and pitch errors both
stay within ``recovery_band_deg`` for ``recovery_hold_s`` (the hold must end inside the interval);
``recovery_time_s`` is measured from the interval start (inf = never; NaN for the whole flight,
which starts in the band, so a number there would mean nothing). A crashed member stops
accumulating at its crash time; an interval it never reached (it starts after the crash or
after the flight's end) is NaN in every figure (``flown`` False), never a perfect 0.0. A tuning
cost takes ``for_cost(metrics)``, where such an interval counts 0 (its crash penalty is
separate), so that the cost and its gradients stay finite.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp

from hexajax.fusion import share
from hexajax.numerics import safe_sqrt
from hexajax.pytree import Leaf, Scalar, pytree_dataclass

RAD2DEG = 180.0 / math.pi
TILT_LIMIT_DEG = 60.0
RATE_LIMIT = 100.0  # |body rate| beyond which the state counts as diverged [rad/s]
SPEED_LIMIT = 100.0  # [m/s]
AIRBORNE_ALTITUDE = 0.1  # [m] above which "altitude < 0" counts as a crash
GROUND_TOLERANCE = 0.1  # [m] below the ground a vehicle that never took off may sink (no contact)


@pytree_dataclass
class IntervalAccumulator:
    """Running sums of one interval (scalars per member)."""

    start: Leaf  # [s]
    end: Leaf
    count: Leaf
    roll_sq: Leaf  # Σ e_φ² [rad²]
    pitch_sq: Leaf
    roll_max: Leaf  # max |e_φ| [rad]
    pitch_max: Leaf
    roll_past: Leaf  # max of the roll past its commanded tilt, away from level [rad] (>= 0)
    pitch_past: Leaf
    alt_sq: Leaf  # Σ (h − h_c)² [m²]
    alt_max: Leaf
    effort: Leaf  # Σ mean_i (Ω_cmd,i / Ω_max)²
    saturated: Leaf  # steps with the allocator at a limit
    activity: Leaf  # Σ mean_i (ΔΩ_cmd,i / Ω_max)² over steps
    estimate_sq: Leaf  # Σ (φ̂ − φ)² + (θ̂ − θ)² [rad²]
    drift_max: Leaf  # max horizontal distance from the position set point [m]
    streak_start: Leaf  # start of the current in-band streak [s]
    recovery: Leaf  # recovery time from interval start [s], inf until recovered


@pytree_dataclass
class Metrics:
    """Final metrics of one flight. Arrays of shape (W+1,): index 0 whole flight, then windows."""

    t_start: Leaf
    t_end: Leaf
    roll_rms_deg: Leaf
    pitch_rms_deg: Leaf
    roll_max_abs_deg: Leaf
    pitch_max_abs_deg: Leaf
    # Overshoot of tilt commands: the furthest the attitude went past its commanded roll (pitch),
    # away from level [deg]; 0 while level is commanded (a step back to level is not counted).
    roll_past_deg: Leaf
    pitch_past_deg: Leaf
    tracking_cost_deg2s: Leaf  # ∫ (e_φ² + e_θ²) dt [deg² s]
    altitude_rms_m: Leaf
    altitude_max_dev_m: Leaf
    control_effort: Leaf  # time mean of mean_i (Ω_cmd,i / Ω_max)² [-]
    saturated_fraction: Leaf  # share of steps with the allocator at a rotor limit
    motor_activity: Leaf  # RMS over steps and rotors of ΔΩ_cmd / Ω_max per step [-]
    estimate_error_deg: Leaf  # RMS of the attitude estimate's roll/pitch error [deg]
    horizontal_max_dev_m: Leaf  # max distance from the horizontal set point [m]
    recovery_time_s: Leaf  # inf: not recovered within the interval
    crashed: Leaf  # bool
    crash_time_s: Leaf  # inf if not crashed
    yaw_rate_final_rad_s: Leaf  # body yaw rate r at the end (or at the crash) [rad/s]
    crash_reason: Leaf  # int index into CRASH_REASONS (0: no crash)
    flown: Scalar = True  # (W+1,) bool: the interval saw at least one step before the end
    # Fault detection and isolation (hexajax.control.fdi; zeros / inf for controllers without):
    fdi_rotors: Scalar = 0  # isolated rotors, a bit mask (bit i: rotor i + 1)
    fdi_time_s: Scalar = math.inf  # first isolation [s]
    fdi_delay_s: Scalar = math.inf  # first isolation of a faulty rotor − its fault onset
    fdi_false_alarms: Scalar = 0  # isolations of a rotor healthy at the time
    fdi_missed: Scalar = 0  # dead or reversed rotors (onset ≥ 1 s before the end) not
    # isolated


@pytree_dataclass
class IsolationLog:
    """Isolations of a flight, judged against the scenario's faults as they happen."""

    rotors: Leaf  # bit mask
    first: Leaf  # [s]
    delay: Leaf  # [s]
    false_alarms: Leaf


def init_isolation_log(dtype) -> IsolationLog:
    inf = jnp.full((), jnp.inf, dtype)
    return IsolationLog(jnp.zeros((), jnp.int32), inf, inf, jnp.zeros((), jnp.int32))


def log_isolations(log: IsolationLog, t, before, after, faulty, onsets) -> IsolationLog:
    """Add the rotors isolated at time t (``after`` & ~``before``, n booleans); ``faulty``: n
    booleans, whether each rotor's fault has started; ``onsets``: n onsets [s] (inf: none)."""
    rotors, first, delay, false = log.rotors, log.first, log.delay, log.false_alarms
    for i, (b, a, bad, onset) in enumerate(zip(before, after, faulty, onsets)):
        new = a & ~b
        rotors = rotors | jnp.where(new, 1 << i, 0)
        first = jnp.where(new & jnp.isinf(first), t, first)
        delay = jnp.where(new & bad & jnp.isinf(delay), t - onset, delay)
        false = false + jnp.where(new & ~bad, 1, 0)
    return IsolationLog(rotors, first, delay, false)


def init_accumulator(window_edges, duration, dtype) -> tuple[IntervalAccumulator, ...]:
    """One accumulator per interval (kept as separate scalars: cheap, vectorised updates)."""
    edges = jnp.asarray(window_edges, dtype)
    bounds = [(jnp.zeros((), dtype), jnp.full((), duration, dtype))]
    bounds += [(edges[j], edges[j + 1]) for j in range(edges.shape[0] - 1)]
    zero = jnp.zeros((), dtype)
    return tuple(
        IntervalAccumulator(
            start,
            end,
            zero,
            zero,
            zero,
            zero,
            zero,
            zero,
            zero,
            zero,
            zero,
            zero,
            zero,
            zero,
            zero,
            zero,
            start,
            jnp.full((), jnp.inf, dtype),
        )
        for start, end in bounds
    )


def _accumulate_interval(a: IntervalAccumulator, t, dt, errors, effort, saturated, band, hold):
    e_roll, e_pitch, past_roll, past_pitch, e_alt, in_band, activity, estimate_sq, drift = errors
    inside = (t >= a.start) & (t < a.end)

    def add(total, value):
        return total + jnp.where(inside, value, 0.0)

    def peak(total, value):
        return jnp.where(inside, jnp.maximum(total, value), total)

    streak = jnp.where(inside & ~in_band, t + dt, a.streak_start)
    done = inside & in_band & (t + dt - streak >= hold - 0.5 * dt) & jnp.isinf(a.recovery)
    return IntervalAccumulator(
        start=a.start,
        end=a.end,
        count=add(a.count, 1.0),
        roll_sq=add(a.roll_sq, e_roll**2),
        pitch_sq=add(a.pitch_sq, e_pitch**2),
        roll_max=peak(a.roll_max, jnp.abs(e_roll)),
        pitch_max=peak(a.pitch_max, jnp.abs(e_pitch)),
        roll_past=peak(a.roll_past, past_roll),
        pitch_past=peak(a.pitch_past, past_pitch),
        alt_sq=add(a.alt_sq, e_alt**2),
        alt_max=peak(a.alt_max, jnp.abs(e_alt)),
        effort=add(a.effort, effort),
        saturated=add(a.saturated, saturated.astype(a.count.dtype)),
        activity=add(a.activity, activity),
        estimate_sq=add(a.estimate_sq, estimate_sq),
        drift_max=peak(a.drift_max, drift),
        streak_start=streak,
        recovery=jnp.where(done, streak - a.start, a.recovery),
    )


def accumulate(
    acc: tuple,
    t,
    dt,
    meas,
    cmd,
    effort,
    saturated,
    band,
    hold,
    activity=0.0,
    estimate_errors=(0.0, 0.0),
    drift=0.0,
    alignment=(0.0, 0.0),
) -> tuple:
    """Add the step at time t (state before the step) to every interval. ``meas`` is the true
    state; ``activity`` mean_i (ΔΩ_cmd,i / Ω_max)² of the step; ``estimate_errors`` the roll and
    pitch errors of the onboard estimate [rad]; ``drift`` the horizontal distance from the
    position set point [m]; ``alignment`` the estimate's roll and pitch error at ground alignment
    [rad] (``hexajax.sensors.SensorState.alignment``).

    The attitude errors are the command minus the true attitude offset by ``alignment``: the
    accelerometer's turn-on bias tilts the aligned estimate by b_a / g for the whole flight, an
    error no gain can see or remove (a pilot or a position loop trims it), and the 5° pass bar
    judges what the gains do (docs/robust_tuning.md, "Is 5° within reach?")."""
    e_roll = cmd.roll - (meas.euler[0] + alignment[0])
    e_pitch = cmd.pitch - (meas.euler[1] + alignment[1])
    e_alt = meas.altitude - cmd.altitude
    in_band = jnp.maximum(jnp.abs(e_roll), jnp.abs(e_pitch)) * RAD2DEG < band
    estimate_sq = estimate_errors[0] ** 2 + estimate_errors[1] ** 2
    # Past the command, away from level: -e sign(command) (overshoot of a tilt step).
    past_roll, past_pitch = -e_roll * jnp.sign(cmd.roll), -e_pitch * jnp.sign(cmd.pitch)
    errors = (e_roll, e_pitch, past_roll, past_pitch, e_alt, in_band, activity, estimate_sq, drift)
    errors = share(errors)
    return tuple(_accumulate_interval(a, t, dt, errors, effort, saturated, band, hold) for a in acc)


CRASH_REASONS = ("none", "ground", "tilt", "rate_limit", "speed_limit", "non_finite")


def crash_reason(body, airborne, non_finite):
    """Why the flight is over (an index into CRASH_REASONS; 0 = still flying): the integrator
    produced a non-finite state (``non_finite``, carried from the step that did), a body rate
    or speed beyond its limit (divergence), tilt > 60°, or the ground: hit after take-off, or
    sunk GROUND_TOLERANCE below it by a vehicle too heavy to take off (there is no contact model).

    ``body`` is the component (structure-of-arrays) state of ``hexajax.dynamics.Body``.
    """
    _, x, y, _ = body.quaternion
    cos_tilt = 1.0 - 2.0 * (x * x + y * y)
    too_fast = jnp.zeros((), bool)
    for rate in body.body_rates:
        too_fast = too_fast | (jnp.abs(rate) > RATE_LIMIT)
    speeding = jnp.zeros((), bool)
    for speed in body.velocity:
        speeding = speeding | (jnp.abs(speed) > SPEED_LIMIT)
    tilted = cos_tilt < math.cos(math.radians(TILT_LIMIT_DEG))
    ground = (airborne & (body.position[2] < 0.0)) | (body.position[2] < -GROUND_TOLERANCE)
    reason = jnp.zeros((), jnp.int32)
    for code, hit in ((1, ground), (2, tilted), (4, speeding), (3, too_fast), (5, non_finite)):
        reason = jnp.where(hit, code, reason)  # later entries take precedence
    return reason


# The per-interval figures: NaN where the interval was not flown.
WINDOWED = (
    "roll_rms_deg",
    "pitch_rms_deg",
    "roll_max_abs_deg",
    "pitch_max_abs_deg",
    "roll_past_deg",
    "pitch_past_deg",
    "tracking_cost_deg2s",
    "altitude_rms_m",
    "altitude_max_dev_m",
    "control_effort",
    "saturated_fraction",
    "motor_activity",
    "estimate_error_deg",
    "horizontal_max_dev_m",
    "recovery_time_s",
)


def finalize(acc: tuple, dt, crashed, crash_time, yaw_rate, reason, log=None, missed=0) -> Metrics:
    """The Metrics of the accumulators (``log``: the IsolationLog of a flight with FDI)."""
    log = log if log is not None else init_isolation_log(crash_time.dtype)

    def col(name):
        return jnp.stack([getattr(a, name) for a in acc], axis=-1)

    flown = col("count") > 0
    n = jnp.maximum(col("count"), 1.0)

    def seen(x):  # the NaN is a constant in the unselected branch: gradients stay finite
        return jnp.where(flown, x, jnp.nan)

    roll_sq, pitch_sq, alt_sq = col("roll_sq"), col("pitch_sq"), col("alt_sq")
    whole = jnp.arange(len(acc)) == 0
    return Metrics(
        t_start=col("start"),
        t_end=col("end"),
        roll_rms_deg=seen(safe_sqrt(roll_sq / n) * RAD2DEG),
        pitch_rms_deg=seen(safe_sqrt(pitch_sq / n) * RAD2DEG),
        roll_max_abs_deg=seen(col("roll_max") * RAD2DEG),
        pitch_max_abs_deg=seen(col("pitch_max") * RAD2DEG),
        roll_past_deg=seen(col("roll_past") * RAD2DEG),
        pitch_past_deg=seen(col("pitch_past") * RAD2DEG),
        tracking_cost_deg2s=seen((roll_sq + pitch_sq) * dt * RAD2DEG**2),
        altitude_rms_m=seen(safe_sqrt(alt_sq / n)),
        altitude_max_dev_m=seen(col("alt_max")),
        control_effort=seen(col("effort") / n),
        saturated_fraction=seen(col("saturated") / n),
        motor_activity=seen(safe_sqrt(col("activity") / n)),
        estimate_error_deg=seen(safe_sqrt(col("estimate_sq") / (2.0 * n)) * RAD2DEG),
        horizontal_max_dev_m=seen(col("drift_max")),
        recovery_time_s=jnp.where(whole, jnp.nan, seen(col("recovery"))),
        crashed=crashed,
        crash_time_s=crash_time,
        yaw_rate_final_rad_s=yaw_rate,
        crash_reason=reason,
        flown=flown,
        fdi_rotors=log.rotors,
        fdi_time_s=log.first,
        fdi_delay_s=log.delay,
        fdi_false_alarms=log.false_alarms,
        fdi_missed=jnp.asarray(missed, jnp.int32),
    )


def for_cost(metrics: Metrics) -> Metrics:
    """``metrics`` with every interval that was not flown counting 0 instead of NaN (recovery
    times are left alone): what a tuning cost sums, so that it and its gradients stay finite."""
    zero = {
        name: jnp.where(metrics.flown, getattr(metrics, name), 0.0)
        for name in WINDOWED
        if name != "recovery_time_s"
    }
    return dataclasses.replace(metrics, **zero)


def overshoot_pct(m: Metrics, window: int):
    """(..., 2) how far roll and pitch went past their +5° tilt steps
    (``CommandSchedule.step_manoeuvre``) in metric interval ``window``, in % of the step; 0 for
    a manoeuvre without tilt steps."""
    from hexajax.scenario import MANOEUVRE_STEP_DEG

    past = jnp.stack([m.roll_past_deg[..., window], m.pitch_past_deg[..., window]], -1)
    return 100.0 * past / MANOEUVRE_STEP_DEG
