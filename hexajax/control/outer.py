"""Heave and yaw loops shared by TDC and PID (the paper: "conventional PI" for both); the
gains of what every controller shares around its attitude law live here too: the position loop
(``position``, hexajax.control.position) and the fault detector (``fdi``, hexajax.control.fdi),
read only when the controller's features switch them on (hexajax.control.features).

Heave is a cascade: altitude error → climb-rate command (P, limited) → PI on climb rate → vertical
acceleration, turned into thrust with hover feed-forward and tilt compensation. Yaw: heading
error → yaw-rate command (P, tapered near the ±π wrap) → PI on body yaw rate r → yaw
moment. Integrators are clamped (anti-windup), since yaw authority disappears after rotor loss.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp

from hexajax.control.fdi import FDIGains
from hexajax.control.position import PositionGains
from hexajax.pytree import Leaf, pytree_dataclass
from hexajax.rotation import wrap_angle
from hexajax.tunable import check_fields, gain


@pytree_dataclass
class OuterGains:
    # Tuning ranges: a decade below the defaults; up to 30 1/s (1.5× the 20 rad/s motors) for
    # the inner climb-rate and yaw-rate loops, where the motor lag limits them (the altitude
    # term drives climb_kp to 27–30 1/s at 12 free gains, experiments/tuning_comparison.py),
    # 10 1/s for the outer ones. The rate limits are flight-envelope settings: not tunable.
    altitude_kp: float = gain(
        default=1.0, lo=0.1, hi=10.0, unit="1/s", why="climb-rate command per altitude error"
    )
    climb_rate_max: float = 2.0  # [m/s]
    climb_kp: float = gain(
        default=4.0, lo=0.4, hi=30.0, unit="1/s", why="vertical acceleration per climb-rate error"
    )
    climb_ki: float = gain(default=2.0, lo=0.05, hi=30.0, unit="1/s^2")
    yaw_kp: float = gain(
        default=1.5, lo=0.1, hi=10.0, unit="1/s", why="yaw-rate command per heading error"
    )
    yaw_rate_max: float = 2.0  # [rad/s]
    yaw_rate_kp: float = gain(
        default=3.0, lo=0.3, hi=30.0, unit="1/s", why="yaw acceleration per yaw-rate error"
    )
    yaw_rate_ki: float = gain(default=1.0, lo=0.05, hi=10.0, unit="1/s^2")
    position: PositionGains = dataclasses.field(default_factory=PositionGains)
    fdi: FDIGains = dataclasses.field(default_factory=FDIGains)

    def __post_init__(self):
        check_fields(self)


@pytree_dataclass
class OuterMemory:
    climb_integral: Leaf  # ∫ climb-rate error [m]
    yaw_integral: Leaf  # ∫ yaw-rate error [rad]


CLIMB_INTEGRAL_ACCEL_MAX = 4.0  # [m/s²] clamp on the integral term's contribution
YAW_INTEGRAL_ACCEL_MAX = 2.0  # [rad/s²]


# The heading command tapers over the last HEADING_TAPER before the ±π wrap, down to a floor of
# HEADING_FLOOR × yaw_rate_max: a plain P law on the wrapped error flips from +yaw_rate_max to
# −yaw_rate_max when the error crosses ±π, and with a rotor dead (unknown to the allocator) that
# yaw-moment step leaks into roll and pitch: a 3.7° attitude transient on the paper scenario at
# the first wrap (17.5 s), under 1° with the taper (docs/reproduction.md). The floor keeps a
# commanded 180° turn from resting at ±π, an equilibrium of a taper to zero; the step left at
# the wrap is 2 × the floor, a twentieth of the plain law's.
HEADING_TAPER = math.radians(45.0)
HEADING_FLOOR = 0.05


def heading_rate_command(g: OuterGains, heading_error):
    """Yaw-rate command [rad/s] for a heading error [rad] on any branch: P, limited, tapered
    near the ±π wrap to HEADING_FLOOR of its limit, the short way round."""
    e = wrap_angle(heading_error)
    rate = jnp.clip(g.yaw_kp * e, -g.yaw_rate_max, g.yaw_rate_max)
    taper = jnp.clip((jnp.pi - jnp.abs(e)) / HEADING_TAPER, 0.0, 1.0)
    floor = HEADING_FLOOR * g.yaw_rate_max
    near = jnp.abs(e) > jnp.pi - HEADING_TAPER
    tapered = jnp.sign(e) * jnp.maximum(jnp.abs(rate) * taper, floor)
    return jnp.where(near, tapered, rate)


def init_outer(dtype) -> OuterMemory:
    return OuterMemory(jnp.zeros((), dtype), jnp.zeros((), dtype))


def heave_yaw(g: OuterGains, mem: OuterMemory, meas, cmd, mass, gravity, inertia_z, dt):
    """Thrust [N] and yaw moment [N m] demands; returns (memory, thrust, yaw_moment)."""
    climb_cmd = jnp.clip(
        g.altitude_kp * (cmd.altitude - meas.altitude), -g.climb_rate_max, g.climb_rate_max
    )
    climb_err = climb_cmd - meas.climb_rate
    i_max = CLIMB_INTEGRAL_ACCEL_MAX / jnp.maximum(g.climb_ki, 1e-6)
    climb_int = jnp.clip(mem.climb_integral + climb_err * dt, -i_max, i_max)
    accel = g.climb_kp * climb_err + g.climb_ki * climb_int
    tilt = jnp.maximum(meas.cos_tilt, 0.5)
    thrust = mass * (gravity + accel) / tilt

    rate_cmd = heading_rate_command(g, cmd.yaw - meas.euler[2])
    rate_err = rate_cmd - meas.body_rates[2]
    y_max = YAW_INTEGRAL_ACCEL_MAX / jnp.maximum(g.yaw_rate_ki, 1e-6)
    yaw_int = jnp.clip(mem.yaw_integral + rate_err * dt, -y_max, y_max)
    yaw_moment = inertia_z * (g.yaw_rate_kp * rate_err + g.yaw_rate_ki * yaw_int)
    return OuterMemory(climb_int, yaw_int), thrust, yaw_moment
