"""Flight metrics accumulated inside the scan, so ensembles need not store trajectories.

Intervals: index 0 is the whole flight [0, duration]; indices 1..W are the scenario's windows
[e_j, e_{j+1}). Tracking errors are command minus Euler angle (raw command, not pre-filtered).
Recovery in an interval: the first time after its start from which roll and pitch errors both
stay within ``recovery_band_deg`` for ``recovery_hold_s`` (the hold must end inside the interval);
``recovery_time_s`` is measured from the interval start (inf = never). A crashed member stops
accumulating at its crash time.
"""

from __future__ import annotations

import math

import jax.numpy as jnp

from hexajax._pytree import pytree_dataclass
from hexajax.numerics import safe_sqrt

RAD2DEG = 180.0 / math.pi
TILT_LIMIT_DEG = 60.0
RATE_LIMIT = 100.0  # |body rate| beyond which the state counts as diverged [rad/s]
SPEED_LIMIT = 100.0  # [m/s]
AIRBORNE_ALTITUDE = 0.1  # [m] above which "altitude < 0" counts as a crash


@pytree_dataclass
class MetricsAccumulator:
    start: jnp.ndarray  # (W+1,) interval starts [s]
    end: jnp.ndarray  # (W+1,)
    count: jnp.ndarray
    roll_sq: jnp.ndarray  # Σ e_φ² [rad²]
    pitch_sq: jnp.ndarray
    roll_max: jnp.ndarray  # max |e_φ| [rad]
    pitch_max: jnp.ndarray
    alt_sq: jnp.ndarray  # Σ (h − h_c)² [m²]
    alt_max: jnp.ndarray
    effort: jnp.ndarray  # Σ mean_i (Ω_cmd,i / Ω_max)²
    saturated: jnp.ndarray  # steps with the allocator at a limit
    streak_start: jnp.ndarray  # start of the current in-band streak [s]
    recovery: jnp.ndarray  # recovery time from interval start [s], inf until recovered


@pytree_dataclass
class Metrics:
    """Final metrics of one flight. Arrays of shape (W+1,): index 0 whole flight, then windows."""

    t_start: jnp.ndarray
    t_end: jnp.ndarray
    roll_rms_deg: jnp.ndarray
    pitch_rms_deg: jnp.ndarray
    roll_max_abs_deg: jnp.ndarray
    pitch_max_abs_deg: jnp.ndarray
    tracking_cost: jnp.ndarray  # ∫ (e_φ² + e_θ²) dt [rad² s]
    altitude_rms_m: jnp.ndarray
    altitude_max_dev_m: jnp.ndarray
    control_effort: jnp.ndarray  # time mean of mean_i (Ω_cmd,i / Ω_max)² [-]
    saturated_fraction: jnp.ndarray
    recovery_time_s: jnp.ndarray  # inf: not recovered within the interval
    crashed: jnp.ndarray  # bool
    crash_time_s: jnp.ndarray  # inf if not crashed
    yaw_rate_final: jnp.ndarray  # body yaw rate r at the end (or at the crash) [rad/s]


def init_accumulator(window_edges, duration, dtype) -> MetricsAccumulator:
    edges = jnp.asarray(window_edges, dtype)
    start = jnp.concatenate([jnp.zeros(1, dtype), edges[:-1]])
    end = jnp.concatenate([jnp.full(1, duration, dtype), edges[1:]])
    zeros = jnp.zeros_like(start)
    return MetricsAccumulator(
        start,
        end,
        zeros,
        zeros,
        zeros,
        zeros,
        zeros,
        zeros,
        zeros,
        zeros,
        zeros,
        start,
        jnp.full_like(start, jnp.inf),
    )


def accumulate(acc: MetricsAccumulator, t, dt, meas, cmd, effort, saturated, band, hold):
    """Add the step at time t (state before the step)."""
    inside = (t >= acc.start) & (t < acc.end)
    e_roll = cmd.roll - meas.euler[0]
    e_pitch = cmd.pitch - meas.euler[1]
    e_alt = meas.altitude - cmd.altitude

    def add(total, value):
        return total + jnp.where(inside, value, 0.0)

    def peak(total, value):
        return jnp.where(inside, jnp.maximum(total, value), total)

    in_band = jnp.maximum(jnp.abs(e_roll), jnp.abs(e_pitch)) * RAD2DEG < band
    streak = jnp.where(inside & ~in_band, t + dt, acc.streak_start)
    done = inside & in_band & (t + dt - streak >= hold - 0.5 * dt) & jnp.isinf(acc.recovery)
    return MetricsAccumulator(
        start=acc.start,
        end=acc.end,
        count=add(acc.count, 1.0),
        roll_sq=add(acc.roll_sq, e_roll**2),
        pitch_sq=add(acc.pitch_sq, e_pitch**2),
        roll_max=peak(acc.roll_max, jnp.abs(e_roll)),
        pitch_max=peak(acc.pitch_max, jnp.abs(e_pitch)),
        alt_sq=add(acc.alt_sq, e_alt**2),
        alt_max=peak(acc.alt_max, jnp.abs(e_alt)),
        effort=add(acc.effort, effort),
        saturated=add(acc.saturated, saturated.astype(acc.count.dtype)),
        streak_start=streak,
        recovery=jnp.where(done, streak - acc.start, acc.recovery),
    )


def crash_condition(state, airborne):
    """True where the flight is over: ground hit after take-off, tilt > 60°, or divergence."""
    q = state.quaternion
    cos_tilt = 1.0 - 2.0 * (q[1] ** 2 + q[2] ** 2)
    finite = jnp.all(
        jnp.array(
            [
                jnp.all(jnp.isfinite(leaf))
                for leaf in (state.position, state.velocity, q, state.body_rates, state.rotor_speed)
            ]
        )
    )
    diverged = (jnp.max(jnp.abs(state.body_rates)) > RATE_LIMIT) | (
        jnp.max(jnp.abs(state.velocity)) > SPEED_LIMIT
    )
    tilted = cos_tilt < math.cos(math.radians(TILT_LIMIT_DEG))
    ground = airborne & (state.position[2] < 0.0)
    return ~finite | diverged | tilted | ground


def finalize(acc: MetricsAccumulator, dt, crashed, crash_time, yaw_rate) -> Metrics:
    n = jnp.maximum(acc.count, 1.0)
    return Metrics(
        t_start=acc.start,
        t_end=acc.end,
        roll_rms_deg=safe_sqrt(acc.roll_sq / n) * RAD2DEG,
        pitch_rms_deg=safe_sqrt(acc.pitch_sq / n) * RAD2DEG,
        roll_max_abs_deg=acc.roll_max * RAD2DEG,
        pitch_max_abs_deg=acc.pitch_max * RAD2DEG,
        tracking_cost=(acc.roll_sq + acc.pitch_sq) * dt,
        altitude_rms_m=safe_sqrt(acc.alt_sq / n),
        altitude_max_dev_m=acc.alt_max,
        control_effort=acc.effort / n,
        saturated_fraction=acc.saturated / n,
        recovery_time_s=acc.recovery,
        crashed=crashed,
        crash_time_s=crash_time,
        yaw_rate_final=yaw_rate,
    )
