"""Wind: log-law shear, 1−cos discrete gust and Dryden turbulence (MIL-F-8785C, docs/physics.md §5).

Every component is switched off by a zero intensity, so that calm and windy members can share one
compiled ensemble. Turbulence is generated inside the rollout from a PRNG key (deterministic per
key) by the exact discretisation of the Dryden shaping filters.

Frames: the mean wind blows towards ``direction`` (inertial, from +x towards +y); turbulence
components u (along the mean wind), v (horizontal, 90° to the left of it) and w (up).
Turbulence uses the low-altitude model with the altitude clamped to [10, 1000] ft, and the
frozen-turbulence airspeed ``V = max(‖v − w_mean‖, airspeed_floor)`` (floor 1 m/s by default:
Taylor's hypothesis fails as V → 0 for a hovering vehicle).
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

from hexajax.pytree import Leaf, Scalar, pytree_dataclass

FT = 0.3048  # [m]
KNOT = 0.514444  # [m/s]
TURBULENCE_W20 = {"light": 15 * KNOT, "moderate": 30 * KNOT, "severe": 45 * KNOT}
N_NOISE = 5  # standard normals per step: u, (v1, v2), (w1, w2)


@pytree_dataclass
class Wind:
    """Wind settings (all traced). Speeds in m/s, times in s, angles in rad."""

    shear_w20: Scalar = 0.0  # mean wind at 20 ft
    shear_z0_ft: Scalar = 0.15  # surface roughness length [ft] (terminal phase)
    direction: Scalar = 0.0  # heading the mean wind blows towards
    gust_amplitude: Leaf = dataclasses.field(
        default_factory=lambda: np.zeros(3)
    )  # (3,) inertial v_m of the 1−cos gust
    gust_onset: Scalar = math.inf
    gust_duration: Scalar = 1.0
    turbulence_w20: Scalar = 0.0  # Dryden intensity W20 (light/moderate/severe: 15/30/45 kt)
    airspeed_floor: Scalar = 1.0  # V floor for frozen turbulence

    @classmethod
    def calm(cls) -> Wind:
        return cls()

    @classmethod
    def paper(cls) -> Wind:
        """Shear, gust and light turbulence for the paper's §4 flight (the paper gives no
        values; these are documented choices)."""
        return cls(
            shear_w20=5.0,
            direction=0.0,
            gust_amplitude=np.array([3.0, 2.0, 0.0]),
            gust_onset=15.0,
            gust_duration=2.0,
            turbulence_w20=TURBULENCE_W20["light"],
        )


@pytree_dataclass
class WindFrame:
    """Constants of one flight's wind, computed once before the rollout (not per step)."""

    cos_heading: Leaf
    sin_heading: Leaf
    shear_scale: Leaf  # W20 / ln(20 ft / z0)


def wind_frame(wind: Wind) -> WindFrame:
    return WindFrame(
        jnp.cos(wind.direction),
        jnp.sin(wind.direction),
        wind.shear_w20 / jnp.log(20.0 / wind.shear_z0_ft),
    )


def shear_speed(wind: Wind, altitude, frame: WindFrame | None = None):
    """Log-law mean wind speed [m/s] at ``altitude`` [m] (held below 3 ft, above 1000 ft)."""
    frame = frame if frame is not None else wind_frame(wind)
    h_ft = jnp.clip(altitude / FT, 3.0, 1000.0)
    return frame.shear_scale * jnp.log(h_ft / wind.shear_z0_ft)


def gust_velocity(wind: Wind, t):
    """1−cos gust (gx, gy, gz) [m/s]: 0 before onset, rising over ``gust_duration``, v_m after."""
    phase = jnp.clip((t - wind.gust_onset) / wind.gust_duration, 0.0, 1.0)
    shape = 0.5 * (1.0 - jnp.cos(jnp.pi * phase))
    return tuple(wind.gust_amplitude[i] * shape for i in range(3))


def mean_wind(wind: Wind, t, altitude, frame: WindFrame | None = None) -> tuple:
    """Shear + gust, inertial components (wx, wy, wz) [m/s]."""
    frame = frame if frame is not None else wind_frame(wind)
    u = shear_speed(wind, altitude, frame)
    gust = gust_velocity(wind, t)
    return (u * frame.cos_heading + gust[0], u * frame.sin_heading + gust[1], gust[2])


def dryden_scales(wind: Wind, altitude):
    """Low-altitude MIL-F-8785C scales: (σ_u, σ_v, σ_w) [m/s], (L_u, L_v, L_w) [m]."""
    h = jnp.clip(altitude / FT, 10.0, 1000.0)
    base = 0.177 + 0.000823 * h
    sigma_w = 0.1 * wind.turbulence_w20
    log_base = jnp.log(base)  # one log for both powers
    sigma_uv = sigma_w * jnp.exp(-0.4 * log_base)
    length_uv = h * jnp.exp(-1.2 * log_base) * FT
    return (sigma_uv, sigma_uv, sigma_w), (length_uv, length_uv, h * FT)


def _exp_moments(x, T):
    """∫0^T τ^n e^{−2aτ} dτ for n = 0, 1, 2 with x = 2aT ≤ 1, by series (no cancellation)."""
    out = []
    for n in range(3):
        term, total = 1.0, 0.0
        for k in range(10):
            total = total + term / (n + 1 + k)
            term = term * (-x) / (k + 1)
        out.append(T ** (n + 1) * total)
    return out


def dryden_step(state, noise, wind: Wind, altitude, airspeed, dt):
    """One exact step of the Dryden shaping filters.

    State (5-tuple): x_u (unit variance AR(1)), and for v and w the pair (z1, z2) of the
    second-order filter with a double pole at −V/L, scaled so that each pair has stationary
    covariance [[1/2, 1/4], [1/4, 1/4]] (unit-intensity white noise input, time in units of L/V).
    ``noise``: 5 standard normals. Returns (new_state, (u, v, w) in wind axes [m/s]).
    """
    (su, sv, sw), (lu, lv, lw) = dryden_scales(wind, altitude)
    v_air = jnp.maximum(airspeed, wind.airspeed_floor)

    # u: H_u = σ √(2L/πV) / (1 + (L/V)s) → AR(1) with unit stationary variance.
    phi_u = jnp.exp(-v_air * dt / lu)
    x_u = phi_u * state[0] + jnp.sqrt(1.0 - phi_u**2) * noise[0]

    def second_order(z1, z2, e1, e2, length):
        # In normalised time s = V t / L the filter is a/(s+1)² with a = 1; step h = V dt / L.
        h = jnp.minimum(v_air * dt / length, 0.5)
        decay = jnp.exp(-h)
        q00, q01, q11 = _exp_moments(2.0 * h, h)
        l00 = jnp.sqrt(q00)
        l10 = q01 / l00
        l11 = jnp.sqrt(jnp.maximum(q11 - l10**2, 0.0))
        z1n = decay * z1 + l00 * e1
        z2n = decay * (z2 + h * z1) + l10 * e1 + l11 * e2
        # Output (√3 z1 + (1 − √3) z2) has unit stationary variance (see docstring).
        out = math.sqrt(3.0) * z1n + (1.0 - math.sqrt(3.0)) * z2n
        return z1n, z2n, out

    v1, v2, out_v = second_order(state[1], state[2], noise[1], noise[2], lv)
    w1, w2, out_w = second_order(state[3], state[4], noise[3], noise[4], lw)
    return (x_u, v1, v2, w1, w2), (su * x_u, sv * out_v, sw * out_w)


def stationary_dryden_state(unit_normal):
    """Map 5 standard normals to a draw from the filters' stationary distribution."""
    # Pair covariance [[1/2, 1/4], [1/4, 1/4]]: Cholesky [[1/√2, 0], [1/(2√2), 1/(2√2)]].
    c = 1.0 / math.sqrt(2.0)
    e = unit_normal
    return (e[0], c * e[1], 0.5 * c * (e[1] + e[2]), c * e[3], 0.5 * c * (e[3] + e[4]))


def turbulence_to_inertial(wind: Wind, turb, frame: WindFrame | None = None):
    """Rotate (u, v, w) from wind axes to inertial components."""
    frame = frame if frame is not None else wind_frame(wind)
    c, s = frame.cos_heading, frame.sin_heading
    return (c * turb[0] - s * turb[1], s * turb[0] + c * turb[1], turb[2])
