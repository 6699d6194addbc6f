"""The protocol an attitude controller implements to fly in every hexajax loop (simulate,
ensembles, tuning, sweeps) — what ``hexajax.control.loop.control_step`` calls, and nothing else.

A controller is a pytree (``hexajax.pytree.pytree_dataclass``): its gains are traced leaves
(vmappable, differentiable), its options static fields (changing one recompiles). Each control
period the loop calls, in order::

    coeffs = controller.prepare(model, dt)            # once per rollout, before the scan
    memory = controller.init_memory(meas, cmd)        # at t = 0
    memory, moments = controller.attitude(memory, coeffs, meas, cmd, dt)
    thrust, yaw_moment from controller.heave_yaw(...) if it is a ``HeaveYaw``, else the shared
    PI heave/yaw loops (hexajax.control.outer) with ``controller.gains.outer``
    rotor commands from controller.allocate(...) if it is an ``Allocates``, else the allocator
    of its features (hexajax.allocation)
    memory = controller.record(memory, bounded_moments)   # what the allocator will realise

``moments`` is the (2,) roll/pitch body-moment demand [N m], or (3,) with the yaw moment for a
law that controls yaw itself (PX4's rate loop; it replaces the yaw loop's); ``meas`` a
``hexajax.control.measurement.Measurement`` (Euler angles and rates, body rates, altitude,
climb rate), ``cmd`` a ``Command`` (altitude, roll, pitch, yaw). ``examples/pd_controller.py``
is a complete user controller.
"""

from __future__ import annotations

from typing import Any, ClassVar, Protocol, runtime_checkable

from hexajax.pytree import pytree_dataclass


@pytree_dataclass
class NoCoefficients:
    """``prepare`` of a controller that precomputes nothing."""


@runtime_checkable
class AttitudeController(Protocol):
    # Read-only members: a controller is a frozen dataclass, changed by dataclasses.replace
    # (the dataclass fields, declared: what dataclasses.replace asks of its argument).
    __dataclass_fields__: ClassVar[dict[str, Any]]

    @property
    def kind(self) -> str:
        """A short name for tables and messages ("tdc", "pid", ...)."""

    @property
    def gains(self) -> Any:
        """A pytree; ``gains.outer`` (OuterGains) unless the controller has heave_yaw."""

    def prepare(self, model, dt) -> Any:
        """Per-rollout constants (a pytree) from the model vehicle and the step [s]."""

    def init_memory(self, meas, cmd) -> Any:
        """The controller's state at t = 0 (a pytree)."""

    def attitude(self, memory, coeffs, meas, cmd, dt) -> tuple[Any, Any]:
        """(new memory, (2,) roll/pitch moment demand [N m])."""

    def record(self, memory, demand) -> Any:
        """Memory after the allocator bounded this step's demand (TDC keeps it as u(t−L))."""


# Optional hooks: a controller that has one is an instance of its protocol (checked by
# isinstance, as control_step does), and the loop calls it instead of the shared part.


@runtime_checkable
class HeaveYaw(Protocol):
    def heave_yaw(self, memory, meas, cmd, model, dt) -> tuple[Any, Any, Any]:
        """(memory, collective thrust [N] or its own command, yaw moment [N m]): the
        controller's own heave and yaw loops instead of the shared ones."""


@runtime_checkable
class Allocates(Protocol):
    def allocate(
        self, alloc, memory, coeffs, thrust, roll, pitch, yaw, model, off=None
    ) -> tuple[Any, Any, Any]:
        """(rotor speed commands (n-tuple) [rad/s], saturated, memory): the controller's own
        allocation of the wrench; ``off`` the rotors the fault detector isolated."""
