"""The paper's PID baseline for roll and pitch (Figs. 8–9).

    u = K_angle (θ_c − θ) + K_i ∫(θ_c − θ) dt − K_rate · q

with u the body moment [N m] (as for TDC). The paper's pitch gains K_θ = 0.2, K_q = −0.5 enter as
``u₃ = K_θ e + K_q q``, i.e. K_angle = 0.2 N m/rad and K_rate = 0.5 N m s/rad; roll K_φ = 0.5,
K_p = 1.0 (fed back with a minus sign). The paper gives no integral gain: 0 by default.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from hexajax.control.features import Features
from hexajax.control.measurement import roll_pitch
from hexajax.control.outer import OuterGains
from hexajax.control.protocol import NoCoefficients
from hexajax.pytree import Leaf, pytree_dataclass, static_field
from hexajax.tunable import gain
from hexajax.vehicle import VehicleParams


@pytree_dataclass
class PIDGains:
    """(2,) arrays ordered [roll, pitch]."""

    # Bounds per unit model inertia, i.e. in rad/s² of commanded acceleration per rad, rad/s
    # and rad s: angle/I = ω², rate/I = 2ζω of the closed loop's second-order response.
    angle_gain: Leaf = gain(
        lo=0.25,
        hi=400.0,
        unit="N m/rad",
        per_inertia=True,
        why="ω² for ω from 0.5 to 20 rad/s (the motors' bandwidth); paper: 14 / 4.4",
    )
    rate_gain: Leaf = gain(
        lo=0.2,
        hi=60.0,
        unit="N m s/rad",
        per_inertia=True,
        why="2ζω up to ζ = 1.5 at 20 rad/s; paper: 29 / 11",
    )
    integral_gain: Leaf = gain(
        lo=0.01,
        hi=500.0,
        unit="N m/(rad s)",
        per_inertia=True,
        why="up to ω³ at ω ≈ 8 rad/s; the paper's 0 lies below the range (a tune starts 5 % "
        "into it)",
    )
    outer: OuterGains = dataclasses.field(default_factory=OuterGains)

    @classmethod
    def paper(cls, vehicle: VehicleParams | None = None) -> PIDGains:
        del vehicle  # the paper's PID gains are absolute
        return cls(
            angle_gain=np.array([0.5, 0.2]),
            rate_gain=np.array([1.0, 0.5]),
            integral_gain=np.zeros(2),
        )


@pytree_dataclass
class PIDMemory:
    integral: Leaf  # ∫ attitude error (2,) [rad s]


@pytree_dataclass
class PID:
    gains: PIDGains
    features: Features = static_field(default=Features())  # allocator, FDI, position hold

    kind = "pid"

    @property
    def unused_gains(self) -> tuple[str, ...]:
        return self.features.unused_gains

    @classmethod
    def paper(cls, vehicle: VehicleParams | None = None) -> PID:
        return cls(PIDGains.paper(vehicle))

    def init_memory(self, meas, cmd) -> PIDMemory:
        return PIDMemory(jnp.zeros_like(roll_pitch(meas.euler)))

    def prepare(self, model: VehicleParams, dt) -> NoCoefficients:
        del model, dt
        return NoCoefficients()

    def attitude(self, mem: PIDMemory, coeffs: NoCoefficients, meas, cmd, dt):
        g = self.gains
        error = jnp.stack([cmd.roll, cmd.pitch]) - roll_pitch(meas.euler)
        integral = mem.integral + error * dt
        demand = (
            g.angle_gain * error
            + g.integral_gain * integral
            - g.rate_gain * roll_pitch(meas.body_rates)
        )
        return PIDMemory(integral), demand

    def record(self, mem: PIDMemory, demand) -> PIDMemory:
        return mem
