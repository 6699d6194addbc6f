"""Position hold: an autopilot's cascaded horizontal position loop around any attitude law.

    v_c = sat(k_p (p_c − p), speed_max)                      position → velocity command (P)
    a_c = k_v (v_c − v) + k_i ∫(v_c − v) dt                  velocity → acceleration (PI)
    θ_c = atan((a_x cψ + a_y sψ) / g),  φ_c = atan((a_x sψ − a_y cψ) cθ_c / g)   (≤ tilt_max)

(the inverse of the tilt → acceleration map of docs/physics.md §1: +θ accelerates along body
+x, +φ along body −y). The attitude commands replace the schedule's roll and pitch; the heave
loop keeps the altitude. The horizontal position and velocity are the true ones (GNSS is not
modelled: its noise and 5–10 Hz rate are not part of this loop's study).
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp

from hexajax.pytree import pytree_dataclass
from hexajax.tunable import check_fields, gain

INTEGRAL_ACCEL_MAX = 2.0  # [m/s²] clamp on the integral term's contribution


@pytree_dataclass
class PositionGains:
    # Defaults: slow enough for the paper's TDC (ω_n 1–1.5 rad/s); an attitude loop of 4 rad/s
    # or more takes kp 1, velocity_kp 3, velocity_ki 0.5 (tests/test_fdi.py).
    kp: float = gain(
        default=0.5,
        lo=0.1,
        hi=5.0,
        unit="1/s",
        why="velocity command per position error; below the velocity loop's",
    )
    velocity_kp: float = gain(
        default=1.0,
        lo=0.2,
        hi=10.0,
        unit="1/s",
        why="acceleration per velocity error; below the attitude loop's",
    )
    velocity_ki: float = gain(
        default=0.1,
        lo=0.01,
        hi=5.0,
        unit="1/s^2",
        why="removes the steady drift a mean wind's drag causes",
    )
    speed_max: float = 3.0  # [m/s] flight-envelope limits: not tunable
    tilt_max_deg: float = 20.0

    def __post_init__(self):
        check_fields(self)


@pytree_dataclass
class PositionMemory:
    integral: tuple  # ∫ velocity error (2,) [m]


def init_position(dtype) -> PositionMemory:
    return PositionMemory((jnp.zeros((), dtype), jnp.zeros((), dtype)))


def position_command(g: PositionGains, mem: PositionMemory, cmd, horizontal, yaw, gravity, dt):
    """(memory, ``cmd`` with roll and pitch from the position loop). ``horizontal`` is
    (x, y, v_x, v_y) [m, m/s] in the inertial frame, ``yaw`` the heading read [rad]."""
    x, y, vx, vy = horizontal
    ex, ey = cmd.x - x, cmd.y - y
    dist = jnp.sqrt(ex * ex + ey * ey + 1e-12)
    scale = jnp.minimum(1.0, g.speed_max / (g.kp * dist))
    errors = (g.kp * ex * scale - vx, g.kp * ey * scale - vy)
    i_max = INTEGRAL_ACCEL_MAX / jnp.maximum(g.velocity_ki, 1e-6)
    integral = tuple(jnp.clip(i + e * dt, -i_max, i_max) for i, e in zip(mem.integral, errors))
    ax, ay = (g.velocity_kp * e + g.velocity_ki * i for e, i in zip(errors, integral))
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    limit = g.tilt_max_deg * math.pi / 180.0
    pitch = jnp.clip(jnp.arctan((ax * c + ay * s) / gravity), -limit, limit)
    roll = jnp.clip(jnp.arctan((ax * s - ay * c) * jnp.cos(pitch) / gravity), -limit, limit)
    return PositionMemory(integral), dataclasses.replace(cmd, roll=roll, pitch=pitch)
