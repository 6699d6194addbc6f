"""One control step: measurement → attitude law → heave/yaw loops → allocation."""

from __future__ import annotations

import jax.numpy as jnp

from hexajax.allocation import Allocator, allocate_components
from hexajax.control.measurement import Command, Measurement
from hexajax.control.outer import OuterMemory, heave_yaw, init_outer
from hexajax.fusion import share
from hexajax.pytree import pytree_dataclass
from hexajax.vehicle import VehicleParams

__all__ = ["ControllerMemory", "control_step", "init_memory"]


@pytree_dataclass
class ControllerMemory:
    attitude: object  # TDCMemory or PIDMemory
    outer: OuterMemory


def init_memory(controller, meas: Measurement, cmd: Command) -> ControllerMemory:
    return ControllerMemory(controller.init_memory(meas, cmd), init_outer(meas.altitude.dtype))


def control_step(
    controller,
    coeffs,
    mem: ControllerMemory,
    meas: Measurement,
    cmd: Command,
    model: VehicleParams,
    alloc: Allocator,
    dt,
):
    """Returns (memory, rotor speed commands (n-tuple) [rad/s], saturated flag, finite flag:
    False when the controller's wrench demand is not finite — the allocator would turn it into
    rotors at rest, so the loop ends the flight instead (crash reason non_finite).

    ``controller`` follows ``hexajax.control.protocol.AttitudeController``; ``coeffs`` is
    ``controller.prepare(model, dt)``, computed once per rollout. A controller with its own
    ``heave_yaw(memory, meas, cmd, model, dt) -> (memory, thrust, yaw moment)`` replaces the
    shared PI heave/yaw loops (``hexajax.control.outer``); one with its own
    ``allocate(alloc, thrust, roll moment, pitch moment, yaw moment) -> (rotor speed commands,
    saturated)`` replaces the yaw-first allocator (``hexajax.allocation``).
    """
    att_mem, moments = controller.attitude(mem.attitude, coeffs, meas, cmd, dt)
    own_outer = getattr(controller, "heave_yaw", None)
    if own_outer is not None:
        outer_mem, thrust, yaw_moment = own_outer(mem.outer, meas, cmd, model, dt)
    else:
        outer_mem, thrust, yaw_moment = heave_yaw(
            controller.gains.outer, mem.outer, meas, cmd, model.mass, model.gravity,
            model.inertia[2], dt,
        )  # fmt: skip
    # Every rotor command depends on the whole wrench: computed once (hexajax.fusion).
    thrust, moments, yaw_moment = share((thrust, moments, yaw_moment))
    finite = jnp.isfinite(thrust) & jnp.all(jnp.isfinite(moments)) & jnp.isfinite(yaw_moment)
    allocate = getattr(controller, "allocate", None) or allocate_components
    rotor_cmd, saturated = allocate(alloc, thrust, moments[0], moments[1], yaw_moment)
    # u(t−L) of the next step is this demand, bounded so that it cannot wind up without limit.
    att_mem = controller.record(att_mem, jnp.clip(moments, -alloc.moment_limit, alloc.moment_limit))
    rotor_cmd = share(rotor_cmd)
    return ControllerMemory(att_mem, outer_mem), rotor_cmd, saturated, finite
