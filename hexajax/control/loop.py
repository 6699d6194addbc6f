"""One control step: measurement → attitude law → heave/yaw loops → allocation."""

from __future__ import annotations

import jax.numpy as jnp

from hexajax._pytree import pytree_dataclass
from hexajax.allocation import Allocator, allocate
from hexajax.control.outer import OuterMemory, heave_yaw, init_outer
from hexajax.dynamics import State
from hexajax.rotation import euler_rates, quat_to_euler
from hexajax.vehicle import VehicleParams


@pytree_dataclass
class Measurement:
    """What the controllers see (full state, no sensor noise)."""

    euler: jnp.ndarray  # (3,) [φ, θ, ψ] [rad]
    euler_rate: jnp.ndarray  # (3,) [φ̇, θ̇, ψ̇] [rad/s]
    body_rates: jnp.ndarray  # (3,) [p, q, r] [rad/s]
    altitude: jnp.ndarray  # [m]
    climb_rate: jnp.ndarray  # [m/s]


@pytree_dataclass
class Command:
    altitude: jnp.ndarray  # [m]
    roll: jnp.ndarray  # [rad]
    pitch: jnp.ndarray  # [rad]
    yaw: jnp.ndarray  # [rad]


@pytree_dataclass
class ControllerMemory:
    attitude: object  # TDCMemory or PIDMemory
    outer: OuterMemory


def measure(state: State) -> Measurement:
    euler = quat_to_euler(state.quaternion)
    return Measurement(
        euler=euler,
        euler_rate=euler_rates(euler, state.body_rates),
        body_rates=state.body_rates,
        altitude=state.position[2],
        climb_rate=state.velocity[2],
    )


def init_memory(controller, meas: Measurement, cmd: Command) -> ControllerMemory:
    return ControllerMemory(controller.init_memory(meas, cmd), init_outer(meas.altitude.dtype))


def control_step(
    controller,
    mem: ControllerMemory,
    meas: Measurement,
    cmd: Command,
    model: VehicleParams,
    alloc: Allocator,
    dt,
):
    """Returns (memory, rotor speed commands (n,) [rad/s], saturated flag)."""
    att_mem, moments = controller.attitude(mem.attitude, meas, cmd, model, dt)
    outer_mem, thrust, yaw_moment = heave_yaw(
        controller.gains.outer,
        mem.outer,
        meas,
        cmd,
        model.mass,
        model.gravity,
        jnp.asarray(model.inertia)[2],
        dt,
    )
    wrench = jnp.stack([thrust, moments[0], moments[1], yaw_moment])
    rotor_cmd, achieved, saturated = allocate(alloc, wrench)
    att_mem = controller.record(att_mem, jnp.clip(moments, -alloc.moment_limit, alloc.moment_limit))
    return ControllerMemory(att_mem, outer_mem), rotor_cmd, saturated
