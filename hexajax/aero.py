"""Aerodynamic forces and moments through which wind acts (physics.md §4, RotorS-style)."""

from __future__ import annotations

import jax.numpy as jnp

from hexajax.numerics import safe_norm
from hexajax.vehicle import VehicleParams


def aerodynamic_wrench(
    vehicle: VehicleParams,
    air_velocity_body: jnp.ndarray,
    body_rates: jnp.ndarray,
    rotor_speed: jnp.ndarray,
    rotor_positions: jnp.ndarray,
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Body-frame force [N] and moment [N m] about the CG from rotor drag, rolling moments and
    airframe drag.

    air_velocity_body: (3,) velocity of the vehicle relative to the air, body frame [m/s].
    body_rates: (3,) [rad/s]; rotor_speed: (n,) [rad/s]; rotor_positions: (n, 3) [m].
    """
    hub_velocity = air_velocity_body + jnp.cross(body_rates, rotor_positions)  # (n, 3)
    in_plane = hub_velocity * jnp.array([1.0, 1.0, 0.0])  # component ⟂ to the rotor axis
    spin = jnp.abs(rotor_speed)[:, None]
    rotor_drag = -vehicle.rotor_drag_coeff * spin * in_plane  # H-force at each hub
    rolling = -vehicle.rolling_moment_coeff * spin * in_plane
    body_drag = (
        -0.5
        * vehicle.air_density
        * vehicle.body_drag_coeff
        * vehicle.body_area
        * safe_norm(air_velocity_body)
        * air_velocity_body
    )
    force = jnp.sum(rotor_drag, axis=0) + body_drag
    moment = jnp.sum(jnp.cross(rotor_positions, rotor_drag) + rolling, axis=0)
    return force, moment
