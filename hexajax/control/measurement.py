"""What the controllers see, and what they are asked to do."""

from __future__ import annotations

import jax.numpy as jnp

from hexajax._pytree import pytree_dataclass
from hexajax.dynamics import Body
from hexajax.rotation import euler_components, euler_rate_components


@pytree_dataclass
class Measurement:
    """What the controllers see (full state, no sensor noise). Vectors are tuples of scalars."""

    euler: tuple  # (φ, θ, ψ) [rad]
    euler_rate: tuple  # (φ̇, θ̇, ψ̇) [rad/s]
    body_rates: tuple  # (p, q, r) [rad/s]
    altitude: jnp.ndarray  # [m]
    climb_rate: jnp.ndarray  # [m/s]


@pytree_dataclass
class Command:
    altitude: jnp.ndarray  # [m]
    roll: jnp.ndarray  # [rad]
    pitch: jnp.ndarray  # [rad]
    yaw: jnp.ndarray  # [rad]


def measure(body: Body) -> Measurement:
    euler = euler_components(body.quaternion)
    return Measurement(
        euler=euler,
        euler_rate=euler_rate_components(euler, body.body_rates),
        body_rates=body.body_rates,
        altitude=body.position[2],
        climb_rate=body.velocity[2],
    )


def roll_pitch(v: tuple) -> jnp.ndarray:
    """(2,) array [roll, pitch] from a 3-tuple."""
    return jnp.stack([v[0], v[1]])
