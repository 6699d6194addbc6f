"""6-DOF rigid body with first-order motors (eq. 3–7, physics.md §2 and §4).

Frames: inertial z up, body x forward / y left / z up. The rotor gyroscopic term follows eq. (3):
``I ω̇ = −ω × Iω − J_r Ω_G (ω × k̂) + τ`` with ``Ω_G = Σ s_i Ω_i`` (eq. (8) prints the q̇ term
with the wrong sign).
"""

from __future__ import annotations

import jax.numpy as jnp

from hexajax._pytree import pytree_dataclass
from hexajax.aero import aerodynamic_wrench
from hexajax.rotation import euler_to_quat, quat_derivative, quat_normalize, quat_to_matrix
from hexajax.vehicle import VehicleParams


@pytree_dataclass
class State:
    """Vehicle state. position (3,) [m] and velocity (3,) [m/s] inertial; quaternion (4,)
    [w, x, y, z] body→inertial; body_rates (3,) [p, q, r] [rad/s]; rotor_speed (n,) [rad/s],
    signed (negative = turning against its design direction)."""

    position: jnp.ndarray
    velocity: jnp.ndarray
    quaternion: jnp.ndarray
    body_rates: jnp.ndarray
    rotor_speed: jnp.ndarray


def initial_state(
    vehicle: VehicleParams,
    position=(0.0, 0.0, 0.0),
    velocity=(0.0, 0.0, 0.0),
    euler=(0.0, 0.0, 0.0),
    body_rates=(0.0, 0.0, 0.0),
    rotor_speed=None,
) -> State:
    """A state from Euler angles (ZYX [φ, θ, ψ], rad); rotor speed defaults to hover."""
    n = vehicle.n_rotors
    if rotor_speed is None:
        rotor_speed = jnp.full((n,), vehicle.hover_rotor_speed())
    dtype = jnp.result_type(float)
    return State(
        position=jnp.asarray(position, dtype),
        velocity=jnp.asarray(velocity, dtype),
        quaternion=euler_to_quat(jnp.asarray(euler, dtype)),
        body_rates=jnp.asarray(body_rates, dtype),
        rotor_speed=jnp.broadcast_to(jnp.asarray(rotor_speed, dtype), (n,)),
    )


def rotor_thrusts(vehicle: VehicleParams, rotor_speed: jnp.ndarray) -> jnp.ndarray:
    """(n,) rotor thrust along body +z [N]: b Ω|Ω| (a reversed rotor pushes down)."""
    return vehicle.thrust_coeff * rotor_speed * jnp.abs(rotor_speed)


def state_derivative(
    state: State,
    vehicle: VehicleParams,
    rotor_target: jnp.ndarray,
    wind: jnp.ndarray,
    rotor_positions: jnp.ndarray,
) -> State:
    """d(state)/dt for rotor-speed targets ``rotor_target`` (n,) [rad/s] (what the motors drive
    towards, faults included) and inertial wind velocity ``wind`` (3,) [m/s]."""
    v = vehicle
    rot = quat_to_matrix(state.quaternion)
    omega, spin = state.body_rates, state.rotor_speed
    thrusts = rotor_thrusts(v, spin)

    air_velocity_body = rot.T @ (state.velocity - wind)
    aero_force, aero_moment = aerodynamic_wrench(v, air_velocity_body, omega, spin, rotor_positions)

    force_body = jnp.stack([0.0 * thrusts[0], 0.0 * thrusts[0], jnp.sum(thrusts)]) + aero_force
    accel = rot @ force_body / v.mass - jnp.array([0.0, 0.0, 1.0]) * v.gravity

    signs = jnp.asarray(v.spin_signs)
    moment = jnp.stack(
        [
            jnp.sum(rotor_positions[:, 1] * thrusts),
            -jnp.sum(rotor_positions[:, 0] * thrusts),
            v.moment_coeff / v.thrust_coeff * jnp.sum(signs * thrusts),
        ]
    )
    inertia = jnp.asarray(v.inertia)
    spin_sum = jnp.sum(signs * spin)  # Ω_G
    gyro = -v.rotor_inertia * spin_sum * jnp.stack([omega[1], -omega[0], 0.0 * omega[2]])
    omega_dot = (moment + aero_moment + gyro - jnp.cross(omega, inertia * omega)) / inertia

    return State(
        position=state.velocity,
        velocity=accel,
        quaternion=quat_derivative(state.quaternion, omega),
        body_rates=omega_dot,
        rotor_speed=v.motor_bandwidth * (rotor_target - spin),
    )


def renormalize(state: State) -> State:
    """Project the quaternion back onto the unit sphere after an integration step."""
    return State(
        position=state.position,
        velocity=state.velocity,
        quaternion=quat_normalize(state.quaternion),
        body_rates=state.body_rates,
        rotor_speed=state.rotor_speed,
    )
