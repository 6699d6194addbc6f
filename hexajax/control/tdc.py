"""The paper's TDC attitude law for roll and pitch (eq. 26–27), in Euler angles and Euler rates.

    u_k = u_ref + B̂⁻¹ [ −θ̈_est + ω_n² (θ_d − θ) − 2 ζ ω_n θ̇ ]

Units (the paper gives none): ``u`` is the body moment demand [N m] on roll (τ_φ) and pitch (τ_θ),
so ``B̂⁻¹`` is an inertia estimate [kg m² = N m per rad/s²]. The paper's "B̂⁻¹ = 5" has no
meaning in these units; its role — the ratio B·B̂⁻¹ of true to assumed effectiveness — is what
matters, and the default ``B̂⁻¹ = Î`` gives B·B̂⁻¹ = 1 on the nominal vehicle.

τ (the paper prints τ = 5.0 without a definition) is taken as the bandwidth [rad/s] of a first-
order pre-filter on the attitude command θ_c → θ_d (the "pre-shaped input" of eq. 13).

Static options (they select code, so changing one recompiles):
- ``delayed_input="command"``: u_ref = u(t−L), the moment demanded at the previous step (bounded
  to ± half the model's full-range moment, so that saturation cannot wind it up without limit);
  θ̈_est is the finite difference of θ̇ over the most recent step.
- ``delayed_input="actuator_model"`` (the INDI form, docs/physics.md §8): u_ref is the output of a
  first-order model of the motors (bandwidth of the model vehicle) driven by the past demands,
  i.e. the moment the rotors are believed to deliver now.
- ``accel_filter=True``: θ̇ passes a first-order low-pass (``accel_filter_bandwidth``) before the
  finite difference; with the actuator model, u_ref passes the same filter (synchronisation).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from hexajax.control.features import Features
from hexajax.control.measurement import roll_pitch
from hexajax.control.outer import OuterGains
from hexajax.pytree import Leaf, Scalar, pytree_dataclass, static_field
from hexajax.tunable import RANGE_KEY, check_fields, gain
from hexajax.vehicle import VehicleParams

DELAYED_INPUTS = ("command", "actuator_model")


@pytree_dataclass
class TDCGains:
    """TDC gains, (2,) arrays ordered [roll, pitch]."""

    # reference-model natural frequency
    omega_n: Leaf = gain(
        lo=0.5,
        hi=12.0,
        unit="rad/s",
        valid=(1e-6, 300.0),
        why="the time-delay estimate assumes a closed loop slower than the 20 rad/s motors; "
        "with zeta = 0.25 the quick training set crashes at 18 rad/s (a cliff in the cost)",
    )
    zeta: Leaf = gain(
        lo=0.2, hi=3.0, unit="-", valid=(1e-6, 50.0), why="reference-model damping ratio"
    )
    b_hat_inv: Leaf = gain(
        lo=0.1,
        hi=1.5,
        unit="kg m^2",
        per_inertia=True,
        valid=(1e-9, 10.0),
        why="B̂⁻¹ [× model inertia]: the command-form loop is stable for B·B̂⁻¹ < 1.95 (ideal "
        "sensing); 1.5 keeps it below that edge for a flown inertia down to 77 % of the model's",
    )
    tau: Leaf = gain(
        lo=0.5,
        hi=100.0,
        unit="rad/s",
        valid=(1e-6, 1000.0),
        why="command pre-filter bandwidth, well below π/dt",
    )
    accel_filter_bandwidth: float = gain(
        default=40.0,
        lo=5.0,
        hi=200.0,
        unit="rad/s",
        valid_lo_open=True,  # 0 freezes it
        why="rate filter before the finite difference (accel_filter=True only): faster than the "
        "closed loop, below the Nyquist rate π/dt = 314 rad/s at dt = 0.01 s",
    )
    outer: OuterGains = dataclasses.field(default_factory=OuterGains)

    def __post_init__(self):
        check_fields(self)

    @classmethod
    def paper(cls, vehicle: VehicleParams | None = None) -> TDCGains:
        """Figs. 6–7: roll ζ = 0.9, ω_n = 1.5; pitch ζ = 0.9, ω_n = 1.0; τ = 5.0; B̂⁻¹ = Î of
        ``vehicle`` (default vehicle if None), see the module docstring."""
        vehicle = vehicle or VehicleParams.default()
        return cls(
            omega_n=np.array([1.5, 1.0]),
            zeta=np.array([0.9, 0.9]),
            b_hat_inv=np.asarray(vehicle.inertia)[:2].copy(),
            tau=np.array([5.0, 5.0]),
        )


@pytree_dataclass
class TDCCoefficients:
    """Per-rollout constants of the TDC law (``TDC.prepare``): first-order filter gains."""

    command: Leaf  # command pre-filter, 1 − exp(−τ dt) (2,)
    rate: Scalar  # rate filter before the finite difference (1: no filter)
    lag: Leaf  # actuator model, 1 − exp(−ω_motor dt)


@pytree_dataclass
class TDCMemory:
    command: Leaf  # pre-filtered attitude command θ_d (2,) [rad]
    rate: Leaf  # (filtered) Euler rate at the previous step (2,) [rad/s]
    u_prev: Leaf  # moment demanded at the previous step, after allocation (2,) [N m]
    u_model: Leaf  # actuator-model output (2,) [N m]
    u_sync: Leaf  # actuator-model output through the rate filter (2,) [N m]


@pytree_dataclass
class TDC:
    gains: TDCGains
    accel_filter: bool = static_field(default=False)
    delayed_input: str = static_field(default="command")
    features: Features = static_field(default=Features())  # allocator, FDI, position hold

    kind = "tdc"

    @classmethod
    def paper(cls, vehicle: VehicleParams | None = None, **options) -> TDC:
        return cls(TDCGains.paper(vehicle), **options)

    @classmethod
    def indi(cls, gains: TDCGains | None = None, vehicle: VehicleParams | None = None) -> TDC:
        """The INDI form (docs/physics.md §8): actuator-model delayed input, synchronised rate
        filter — the form whose stable range survives sensor latency."""
        return cls(
            gains or TDCGains.paper(vehicle), accel_filter=True, delayed_input="actuator_model"
        )

    @property
    def form(self) -> str:
        """ "indi" for the INDI form, else "tdc" (what tables and gains files call it)."""
        indi = self.accel_filter and self.delayed_input == "actuator_model"
        return "indi" if indi else "tdc"

    @property
    def range_overrides(self) -> dict:
        """Tuning ranges of this form where they differ from the declared ones: the INDI form's
        loop stays stable to B·B̂⁻¹ = 11.5 (ideal sensing; 2.5 typical, docs/physics.md §8),
        so its B̂⁻¹ is searched to 8 Î, not to the command form's 1.5 Î."""
        if self.form != "indi":
            return {}
        declared = TDCGains.__dataclass_fields__["b_hat_inv"].metadata[RANGE_KEY]
        return {
            "b_hat_inv": dataclasses.replace(
                declared,
                hi=8.0,
                why="B̂⁻¹ [× model inertia], INDI form: stable below 11.5 (ideal "
                "sensing), 2.5 (typical)",
            )
        }

    @property
    def unused_gains(self) -> tuple[str, ...]:
        """Declared gains this form does not read (tuning them would do nothing)."""
        own = () if self.accel_filter else ("accel_filter_bandwidth",)
        return own + self.features.unused_gains

    def __post_init__(self):
        if self.delayed_input not in DELAYED_INPUTS:
            raise ValueError(
                f"controller.delayed_input: unknown {self.delayed_input!r}; "
                f"allowed: {', '.join(DELAYED_INPUTS)}"
            )

    def init_memory(self, meas, cmd) -> TDCMemory:
        angles = jnp.stack([cmd.roll, cmd.pitch])
        zeros = jnp.zeros_like(angles)
        return TDCMemory(angles, roll_pitch(meas.euler_rate), zeros, zeros, zeros)

    def prepare(self, model: VehicleParams, dt) -> TDCCoefficients:
        """Filter coefficients of one rollout, computed once before the scan."""
        g = self.gains
        return TDCCoefficients(
            command=1.0 - jnp.exp(-jnp.asarray(g.tau) * dt),
            rate=1.0 - jnp.exp(-g.accel_filter_bandwidth * dt) if self.accel_filter else 1.0,
            lag=1.0 - jnp.exp(-model.motor_bandwidth * dt),
        )

    def attitude(self, mem: TDCMemory, coeffs: TDCCoefficients, meas, cmd, dt):
        """Roll/pitch moment demand (2,) [N m]; returns (memory, demand).

        ``coeffs`` is ``self.prepare(model, dt)``.
        """
        g = self.gains
        target = jnp.stack([cmd.roll, cmd.pitch])
        command = mem.command + coeffs.command * (target - mem.command)
        angle, rate = roll_pitch(meas.euler), roll_pitch(meas.euler_rate)

        beta = coeffs.rate
        rate_f = mem.rate + beta * (rate - mem.rate)
        accel = (rate_f - mem.rate) / dt

        if self.delayed_input == "command":
            u_model, u_sync, u_ref = mem.u_model, mem.u_sync, mem.u_prev
        else:
            lag = coeffs.lag
            u_model = mem.u_model + lag * (mem.u_prev - mem.u_model)
            u_sync = mem.u_sync + beta * (u_model - mem.u_sync)
            u_ref = u_sync

        wn = g.omega_n
        desired = wn**2 * (command - angle) - 2.0 * g.zeta * wn * rate
        demand = u_ref + g.b_hat_inv * (desired - accel)
        return TDCMemory(command, rate_f, mem.u_prev, u_model, u_sync), demand

    def record(self, mem: TDCMemory, demand) -> TDCMemory:
        """Keep this step's (bounded) demand as u(t−L) for the next one."""
        return dataclasses.replace(mem, u_prev=demand)
