"""The protocol an attitude controller implements to fly in every hexajax loop (simulate,
ensembles, tuning, sweeps) — what ``hexajax.control.loop.control_step`` calls, and nothing else.

A controller is a pytree (``hexajax.pytree.pytree_dataclass``): its gains are traced leaves
(vmappable, differentiable), its options static fields (changing one recompiles). Each control
period the loop calls, in order::

    coeffs = controller.prepare(model, dt)            # once per rollout, before the scan
    memory = controller.init_memory(meas, cmd)        # at t = 0
    memory, moments = controller.attitude(memory, coeffs, meas, cmd, dt)
    thrust, yaw_moment from controller.heave_yaw(...) if it defines one, else the shared PI
    heave/yaw loops (hexajax.control.outer) with ``controller.gains.outer``
    rotor commands from controller.allocate(...) if it defines one, else the yaw-first allocator
    memory = controller.record(memory, bounded_moments)   # what the allocator will realise

``moments`` is the (2,) roll/pitch body-moment demand [N m]; ``meas`` a
``hexajax.control.measurement.Measurement`` (Euler angles and rates, body rates, altitude,
climb rate), ``cmd`` a ``Command`` (altitude, roll, pitch, yaw). ``examples/pd_controller.py``
is a complete user controller.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

from hexajax.pytree import pytree_dataclass


@pytree_dataclass
class NoCoefficients:
    """``prepare`` of a controller that precomputes nothing."""


@runtime_checkable
class AttitudeController(Protocol):
    # Read-only members: a controller is a frozen dataclass, changed by dataclasses.replace.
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
