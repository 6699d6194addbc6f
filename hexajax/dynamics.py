"""6-DOF rigid body with spinning rotors and first-order motors (docs/physics.md §2 and §4).

Frames: inertial z up, body x forward / y left / z up. Rotor i's reaction torque on the body is
``+s_i d Ω_i²`` ẑ, so it spins about ``−s_i ẑ`` and the rotors carry the angular momentum
``h = −J_r Ω_G ẑ`` with ``Ω_G = Σ s_i Ω_i``. Euler's equation of the body with its rotors,
``I ω̇ = τ − ω × Iω − ω × h − ḣ``, then holds the gyroscopic torque ``+J_r Ω_G (q, −p, 0)`` and
the spin-up reaction ``+J_r Σ s_i Ω̇_i`` about z (docs/physics.md §2 derives both and says where
the paper's eq. (3) sign sits). Aerodynamics (docs/physics.md §4) act through the air-relative
velocity ``v_a = Rᵀ (v − w)``: rotor H-force ``−c_D |Ω_i| v_i⊥`` and inflow drag
``−k_z |Ω_i| v_i,z`` at each hub, rolling moment ``+c_R s_i Ω_i v_i⊥`` (its sign follows the
spin direction), airframe drag ``−½ ρ C_D A |v_a| v_a``.

The integrated state is a structure of arrays (``Body``: one array per vector component, see
``hexajax.vec``); ``State`` is the public form with (3,)/(4,) vectors.
"""

from __future__ import annotations

import jax.numpy as jnp

from hexajax import vec
from hexajax.fusion import share
from hexajax.pytree import Leaf, pytree_dataclass
from hexajax.rotation import euler_to_quat
from hexajax.vehicle import VehicleParams


@pytree_dataclass
class State:
    """Vehicle state. position (3,) [m] and velocity (3,) [m/s] inertial; quaternion (4,)
    [w, x, y, z] body→inertial; body_rates (3,) [p, q, r] [rad/s]; rotor_speed (n,) [rad/s],
    signed (negative = turning against its design direction)."""

    position: Leaf
    velocity: Leaf
    quaternion: Leaf
    body_rates: Leaf
    rotor_speed: Leaf


@pytree_dataclass
class Body:
    """``State`` as tuples of components (the form the rollout integrates)."""

    position: tuple
    velocity: tuple
    quaternion: tuple
    body_rates: tuple
    rotor_speed: tuple


def components(a) -> tuple:
    """Split the last axis of an array into a tuple of arrays."""
    return tuple(a[..., i] for i in range(a.shape[-1]))


def to_body(state: State) -> Body:
    leaves = (state.position, state.velocity, state.quaternion, state.body_rates, state.rotor_speed)
    return Body(*(components(jnp.asarray(leaf)) for leaf in leaves))


def to_state(body: Body) -> State:
    return State(
        *(
            jnp.stack(part, axis=-1)
            for part in (
                body.position,
                body.velocity,
                body.quaternion,
                body.body_rates,
                body.rotor_speed,
            )
        )
    )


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


def rotor_thrusts(vehicle: VehicleParams, rotor_speed):
    """(n,) rotor thrust along body +z [N] in still air: b Ω|Ω| + k₁ Ω (a reversed rotor pushes
    down)."""
    v = vehicle
    return v.thrust_coeff * rotor_speed * jnp.abs(rotor_speed) + v.thrust_coeff_linear * rotor_speed


def motor_rate(vehicle: VehicleParams, target, spin):
    """dΩ/dt [rad/s²] of one motor driving from ``spin`` towards ``target``:
    ``λ (c − Ω) + κ (c|c| − Ω|Ω|)`` with the spin-up or the spin-down pair (λ, κ) (§2). It spins
    up while the target is further from rest than the rotor, in the same direction."""
    v = vehicle
    up = (jnp.abs(target) > jnp.abs(spin)) & (target * spin >= 0.0)
    bandwidth = jnp.where(up, v.motor_bandwidth, v.motor_bandwidth * v.motor_spin_down_ratio)
    quadratic = jnp.where(up, v.motor_quadratic_up, v.motor_quadratic_down)
    squares = target * jnp.abs(target) - spin * jnp.abs(spin)
    return bandwidth * (target - spin) + quadratic * squares


def optional_rotor_terms(vehicle: VehicleParams, rotor_speed: tuple, hubs: tuple, va, pq):
    """(fz, mx, my, mz) of the optional rotor terms (§2, §4): the linear thrust and torque curve
    terms k₁ Ω and s d₁ Ω, and the inflow drag −k_z |Ω| v_z along each rotor axis at its hub.

    Kept apart from the default terms and added to their sums at the end: with the coefficients
    at 0 the sums gain an exact 0 and the default model keeps its last bits (XLA contracts
    multiplies into neighbouring adds, so any term woven into the default sums would move them;
    tests/test_model_terms.py pins them)."""
    v = vehicle
    p, q = pq
    fz = mx = my = mz = 0.0
    for spin, (hx, hy, _), sign in zip(rotor_speed, hubs, v.spin_signs):
        hub_vz = va[2] + p * hy - q * hx  # air velocity at the hub along the rotor axis
        axial = v.thrust_coeff_linear * spin - v.inflow_drag_coeff * jnp.abs(spin) * hub_vz
        fz, mx, my = fz + axial, mx + hy * axial, my - hx * axial
        mz = mz + v.moment_coeff_linear * sign * spin
    return fz, mx, my, mz


def body_derivative(b: Body, vehicle: VehicleParams, rotor_target: tuple, wind: tuple, hubs: tuple):
    """d(body)/dt. rotor_target: n speeds [rad/s] the motors drive towards (faults included);
    wind: inertial (wx, wy, wz) [m/s]; hubs: n hub positions (x, y, z) in the body frame [m]."""
    v = vehicle
    # share(): each of these feeds several outputs; computed once per stage (hexajax.fusion).
    rows = share(vec.quat_rotation(b.quaternion))
    p, q, r = b.body_rates
    va = share(vec.matTvec(rows, vec.sub(b.velocity, wind)))  # air-relative velocity, body frame
    rotor_dot = tuple(
        motor_rate(v, target, spin) for target, spin in zip(rotor_target, b.rotor_speed)
    )
    fx = fy = fz = mx = my = mz = omega_g = omega_g_dot = 0.0
    for spin, spin_dot, (hx, hy, hz), sign in zip(b.rotor_speed, rotor_dot, hubs, v.spin_signs):
        mag = jnp.abs(spin)
        thrust = v.thrust_coeff * spin * mag  # b Ω|Ω|: a reversed rotor pushes down
        hub_vx = va[0] + q * hz - r * hy  # in-plane air velocity at the hub
        hub_vy = va[1] + r * hx - p * hz
        drag_x = -v.rotor_drag_coeff * mag * hub_vx
        drag_y = -v.rotor_drag_coeff * mag * hub_vy
        # The advancing blade's side lifts: the moment turns with the spin direction (§4).
        rolling = v.rolling_moment_coeff * sign * spin
        fx, fy, fz = fx + drag_x, fy + drag_y, fz + thrust
        mx = mx + hy * thrust - hz * drag_y + rolling * hub_vx
        my = my - hx * thrust + hz * drag_x + rolling * hub_vy
        mz = mz + v.moment_coeff * sign * spin * mag + hx * drag_y - hy * drag_x
        omega_g = omega_g + sign * spin
        omega_g_dot = omega_g_dot + sign * spin_dot
    fx, fy, fz, mx, my, mz, omega_g = share((fx, fy, fz, mx, my, mz, omega_g))
    extra = optional_rotor_terms(v, b.rotor_speed, hubs, va, (p, q))
    fz, mx, my, mz = (a + e for a, e in zip((fz, mx, my, mz), extra))
    airspeed = jnp.sqrt(vec.dot(va, va) + 1e-18)
    body_drag = -0.5 * v.air_density * v.body_drag_coeff * v.body_area * airspeed
    force = (fx + body_drag * va[0], fy + body_drag * va[1], fz + body_drag * va[2])
    ax, ay, az = vec.scale(1.0 / v.mass, vec.matvec(rows, force))

    # Rotor angular momentum h = −J_r Ω_G ẑ: gyroscopic −ω × h = J_r Ω_G (q, −p, 0), spin-up −ḣ.
    mx = mx + v.rotor_inertia * omega_g * q
    my = my - v.rotor_inertia * omega_g * p
    mz = mz + v.rotor_inertia * omega_g_dot
    ix, iy, iz = (v.inertia[i] for i in range(3))
    omega_dot = (
        (mx - (iz - iy) * q * r) / ix,
        (my - (ix - iz) * r * p) / iy,
        (mz - (iy - ix) * p * q) / iz,
    )
    return Body(
        position=b.velocity,
        velocity=(ax, ay, az - v.gravity),
        quaternion=vec.quat_derivative(b.quaternion, b.body_rates),
        body_rates=omega_dot,
        rotor_speed=rotor_dot,
    )


def renormalize(b: Body) -> Body:
    """Project the quaternion back onto the unit sphere after an integration step."""
    inv = 1.0 / jnp.sqrt(vec.dot(b.quaternion, b.quaternion))
    return Body(b.position, b.velocity, vec.scale(inv, b.quaternion), b.body_rates, b.rotor_speed)


def hub_positions(vehicle: VehicleParams) -> tuple:
    """n hub positions as (x, y, z) scalar triples [m]."""
    pos = vehicle.rotor_positions()
    return tuple((pos[i, 0], pos[i, 1], pos[i, 2]) for i in range(vehicle.n_rotors))


def state_derivative(state: State, vehicle: VehicleParams, rotor_target, wind) -> State:
    """d(state)/dt in the public (array) form: rotor_target (n,) [rad/s], wind (3,) [m/s]."""
    wind = components(jnp.asarray(wind))
    target = components(jnp.asarray(rotor_target))
    d = body_derivative(to_body(state), vehicle, target, wind, hub_positions(vehicle))
    return to_state(d)
