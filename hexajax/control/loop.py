"""One control step: measurement → (position loop) → attitude law → heave/yaw loops → (fault
detection) → allocation. The controller's ``features`` (hexajax.control.features) decide which
of the bracketed parts run; each choice builds its own step (nothing branches inside it)."""

from __future__ import annotations

import jax.numpy as jnp

from hexajax.allocation import (
    WLS_STEP_ITERATIONS,
    Allocator,
    allocate_components,
    allocate_wls,
    wls_start,
)
from hexajax.control import fdi
from hexajax.control.features import Features
from hexajax.control.measurement import Command, Measurement
from hexajax.control.outer import OuterMemory, heave_yaw, init_outer
from hexajax.control.position import PositionMemory, init_position, position_command
from hexajax.control.protocol import Allocates, HeaveYaw
from hexajax.fusion import share
from hexajax.pytree import pytree_dataclass
from hexajax.vehicle import VehicleParams

__all__ = [
    "ControllerMemory",
    "LoopCoefficients",
    "control_step",
    "features_of",
    "init_memory",
    "prepare",
]


@pytree_dataclass
class ControllerMemory:
    attitude: object  # TDCMemory or PIDMemory
    outer: OuterMemory
    position: PositionMemory | None = None  # position hold only
    fdi: fdi.FDIMemory | None = None  # fault detection only
    allocation: tuple | None = None  # wls allocator: warm-start state (hexajax.boxqp)


@pytree_dataclass
class LoopCoefficients:
    """Per-rollout constants: the controller's own (``controller.prepare``) and the FDI's."""

    attitude: object
    fdi: fdi.FDICoefficients | None = None


def features_of(controller) -> Features:
    """The controller's features (a user controller without the field has none)."""
    return getattr(controller, "features", Features())


def prepare(controller, model: VehicleParams, dt) -> LoopCoefficients:
    """Computed once per rollout, before the scan."""
    detector = None
    if features_of(controller).fdi:
        detector = fdi.prepare(controller.gains.outer.fdi, model, dt)
    return LoopCoefficients(controller.prepare(model, dt), detector)


def _allocator(alloc: Allocator | None) -> Allocator:
    if alloc is None:
        raise ValueError("alloc: the wls allocator starts from the Allocator of the flight")
    return alloc


def init_memory(
    controller, meas: Measurement, cmd: Command, rotor_speed=None, alloc: Allocator | None = None
) -> ControllerMemory:
    """Memory at t = 0; ``rotor_speed`` (n-tuple) starts the fault detector's motor model and
    the wls allocator (of ``alloc``) from the rotors as they spin."""
    feats = features_of(controller)
    dtype = meas.altitude.dtype
    wls = feats.allocator == "wls" and not isinstance(controller, Allocates)
    return ControllerMemory(
        controller.init_memory(meas, cmd),
        init_outer(dtype),
        init_position(dtype) if feats.hold else None,
        fdi.init_memory(meas.body_rates, tuple(rotor_speed)) if feats.fdi else None,
        wls_start(_allocator(alloc), tuple(rotor_speed)) if wls else None,
    )


def control_step(
    controller,
    coeffs: LoopCoefficients,
    mem: ControllerMemory,
    meas: Measurement,
    cmd: Command,
    model: VehicleParams,
    alloc: Allocator,
    dt,
    horizontal=None,
):
    """Returns (memory, rotor speed commands (n-tuple) [rad/s], saturated flag, finite flag,
    the command the attitude law followed). The finite flag is False when the controller's
    wrench demand or the rotor commands are not finite — the allocator or the motors would turn
    them into some rotor speed, so the loop ends the flight instead (crash reason non_finite).

    ``controller`` follows ``hexajax.control.protocol.AttitudeController``; ``coeffs`` is
    ``prepare(controller, model, dt)``, computed once per rollout; ``horizontal`` the
    (x, y, v_x, v_y) the position loop reads (position hold only). A controller with its own
    ``heave_yaw(memory, meas, cmd, model, dt) -> (memory, thrust, yaw moment)`` replaces the
    shared PI heave/yaw loops (``hexajax.control.outer``); an attitude law that returns three
    moments (roll, pitch, yaw: PX4's) controls yaw itself, and the loops' yaw moment is not
    used. One with its own ``allocate(alloc, attitude memory, coefficients, thrust, roll, pitch,
    yaw, model, off=isolated rotors or None) -> (rotor speed commands, saturated, attitude
    memory)`` replaces the allocator of its features (``hexajax.allocation``) and may keep the
    allocator's feedback in its memory (``hexajax.px4``: its units are its own).
    """
    feats = features_of(controller)
    position_mem, detector, allocation = mem.position, mem.fdi, mem.allocation
    # A feature's memory is in the carry exactly when the feature is on (init_memory, prepare).
    if feats.hold:
        assert position_mem is not None
        position_mem, cmd = position_command(
            controller.gains.outer.position,
            position_mem,
            cmd,
            horizontal,
            meas.euler[2],
            model.gravity,
            dt,
        )
    if feats.fdi:
        assert detector is not None and coeffs.fdi is not None
        detector = fdi.detect(controller.gains.outer.fdi, coeffs.fdi, detector, meas, dt)
    att_mem, moments = controller.attitude(mem.attitude, coeffs.attitude, meas, cmd, dt)
    if isinstance(controller, HeaveYaw):
        outer_mem, thrust, yaw_moment = controller.heave_yaw(mem.outer, meas, cmd, model, dt)
    else:
        outer_mem, thrust, yaw_moment = heave_yaw(
            controller.gains.outer,
            mem.outer,
            meas,
            cmd,
            model.mass,
            model.gravity,
            model.inertia[2],
            dt,
        )
    if moments.shape[0] == 3:  # the attitude law controls yaw too
        moments, yaw_moment = moments[:2], moments[2]
    # Every rotor command depends on the whole wrench: computed once (hexajax.fusion).
    thrust, moments, yaw_moment = share((thrust, moments, yaw_moment))
    finite = jnp.isfinite(thrust) & jnp.all(jnp.isfinite(moments)) & jnp.isfinite(yaw_moment)
    wrench = (thrust, moments[0], moments[1], yaw_moment)
    if isinstance(controller, Allocates):
        off = detector.isolated if detector is not None else None
        rotor_cmd, saturated, att_mem = controller.allocate(
            alloc, att_mem, coeffs.attitude, *wrench, model, off=off
        )
    elif feats.allocator == "wls":
        off = detector.isolated if detector is not None else None
        rotor_cmd, saturated, allocation = allocate_wls(
            alloc, *wrench, off=off, start=mem.allocation, iterations=WLS_STEP_ITERATIONS
        )
    else:
        rotor_cmd, saturated = allocate_components(alloc, *wrench)
    # u(t−L) of the next step is this demand, bounded so that it cannot wind up without limit.
    att_mem = controller.record(att_mem, jnp.clip(moments, -alloc.moment_limit, alloc.moment_limit))
    rotor_cmd = share(rotor_cmd)
    # A non-finite rotor command (a singular mix, say) ends the flight as non_finite too: the
    # motors would clip it to some speed and the flight would end as something it was not.
    finite = finite & jnp.all(jnp.isfinite(jnp.stack(rotor_cmd)))
    if detector is not None:
        assert coeffs.fdi is not None
        detector = fdi.advance(coeffs.fdi, detector, rotor_cmd)
    memory = ControllerMemory(att_mem, outer_mem, position_mem, detector, allocation)
    return memory, rotor_cmd, saturated, finite, cmd
