"""What the controllers see, and what they are asked to do."""

from __future__ import annotations

import jax.numpy as jnp

from hexajax.dynamics import Body
from hexajax.fusion import share
from hexajax.pytree import Leaf, Scalar, pytree_dataclass
from hexajax.rotation import euler_components, euler_rate_components


@pytree_dataclass
class Measurement:
    """What the controllers see: the true state, or the onboard estimate of it
    (``hexajax.sensors``). Vectors are tuples of scalars."""

    euler: tuple  # (φ, θ, ψ) [rad]
    euler_rate: tuple  # (φ̇, θ̇, ψ̇) [rad/s]
    body_rates: tuple  # (p, q, r) [rad/s]
    altitude: Leaf  # [m]
    climb_rate: Leaf  # [m/s]
    cos_tilt: Leaf  # cos φ cos θ: body z · inertial z


@pytree_dataclass
class Command:
    altitude: Leaf  # [m]
    roll: Leaf  # [rad]
    pitch: Leaf  # [rad]
    yaw: Leaf  # [rad]
    x: Scalar = 0.0  # horizontal position set point [m] (position hold only)
    y: Scalar = 0.0


def measure(body: Body) -> Measurement:
    """The exact Measurement of a state."""
    return measure_from(body.quaternion, body.body_rates, body.position[2], body.velocity[2])


def measure_from(quaternion, body_rates, altitude, climb_rate) -> Measurement:
    """The Measurement of an attitude (4-tuple), body rates (3-tuple), altitude and climb rate
    (the true ones, or an estimator's)."""
    euler = euler_components(quaternion)
    # sin/cos of roll and pitch straight from the rotation matrix (no trigonometric calls):
    # R[2] = (−sθ, sφ cθ, cφ cθ).
    w, x, y, z = quaternion
    sin_roll_cos_pitch = 2 * (y * z + w * x)
    cos_roll_cos_pitch = 1 - 2 * (x * x + y * y)
    cos_pitch = jnp.sqrt(sin_roll_cos_pitch**2 + cos_roll_cos_pitch**2)
    trig = (
        sin_roll_cos_pitch / cos_pitch,
        cos_roll_cos_pitch / cos_pitch,
        2 * (w * y - x * z),
        cos_pitch,
    )
    euler, trig = share((euler, trig))
    return Measurement(
        euler=euler,
        euler_rate=euler_rate_components(euler, body_rates, trig),
        body_rates=tuple(body_rates),
        altitude=altitude,
        climb_rate=climb_rate,
        cos_tilt=cos_roll_cos_pitch,
    )


def roll_pitch(v: tuple) -> jnp.ndarray:
    """(2,) array [roll, pitch] from a 3-tuple."""
    return jnp.stack([v[0], v[1]])
