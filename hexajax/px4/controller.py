"""The ``px4`` controller kind: PX4's attitude and rate control (``hexajax.px4.attitude``) and
control allocation (``hexajax.px4.allocation``) in hexajax's loop
(``hexajax.control.protocol``).

Each control period, at the loop's rate (PX4 runs its rate loop at the gyro rate):

    gyro → IMU_GYRO_CUTOFF low-pass → rates → difference quotient → IMU_DGYRO_CUTOFF → ω̇
    attitude set point → rate set point → rate PID → torque (normalised, MC_YAW_TQ_CUTOFF on yaw)
    altitude → hexajax's heave loop (for PX4's altitude control) → collective thrust (normalised)
    torque, thrust → PX4's allocation → rotor outputs u ∈ [0, 1] → THR_MDL_FAC → rotor speed

A rotor output u commands the speed Ω_min + s (Ω_max − Ω_min) of the model vehicle, with s the
signal of PX4's thrust model (``THR_MDL_FAC`` f): u = f s² + (1 − f) s. The collective the
heave loop asks for in newtons is normalised through the model's own rotor curve, as a
converged hover-thrust estimate (``MPC_THR_HOVER``) would. What is not modelled is listed in
docs/px4.md.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from hexajax import filters
from hexajax.control.features import Features
from hexajax.control.outer import heave_yaw
from hexajax.px4 import allocation
from hexajax.px4.attitude import integrate, rate_setpoint, rate_torque
from hexajax.px4.gains import PX4Gains
from hexajax.pytree import Leaf, pytree_dataclass, static_field
from hexajax.rotation import euler_to_quat
from hexajax.vehicle import VehicleParams

OUTER_YAW = ("outer.yaw_kp", "outer.yaw_rate_kp", "outer.yaw_rate_ki")  # PX4 controls yaw itself


@dataclasses.dataclass(frozen=True)
class Airframe:
    """What PX4's allocator believes about the rotors: ``CA_ROTOR{i}_PX/PY/KM`` (PX4's body
    frame FRD; positions in any unit, the normalisation removes it)."""

    px: tuple[float, ...]
    py: tuple[float, ...]
    km: tuple[float, ...]

    def __post_init__(self):
        n = len(self.px)
        if not (len(self.py) == len(self.km) == n) or not 4 <= n <= 12:
            raise ValueError(
                f"CA_ROTOR_COUNT: need 4 to 12 rotors with PX, PY and KM each, "
                f"got {len(self.px)}, {len(self.py)}, {len(self.km)}"
            )

    @property
    def n_rotors(self) -> int:
        return len(self.px)

    @classmethod
    def of(cls, vehicle: VehicleParams) -> Airframe:
        """The geometry of a hexajax vehicle in PX4's terms (``vehicle_geometry``), as numbers."""
        r = lambda v: tuple(float(f"{x:.6g}") for x in np.asarray(v))  # noqa: E731
        return cls(*(r(v) for v in vehicle_geometry(vehicle)))

    def effectiveness(self) -> jnp.ndarray:
        return allocation.effectiveness(self.px, self.py, self.km)


def vehicle_geometry(vehicle: VehicleParams) -> tuple:
    """(PX, PY, KM) of a (possibly traced) hexajax vehicle: FRD positions [m] (y and the yaw
    sense flip), KM = moment / thrust coefficient, positive for a counter-clockwise rotor
    (hexajax spin sign −1)."""
    pos = vehicle.rotor_positions()
    km = -jnp.asarray(vehicle.spin_signs) * (vehicle.moment_coeff / vehicle.thrust_coeff)
    return pos[:, 0], -pos[:, 1], km


@pytree_dataclass
class PX4Coefficients:
    gyro: tuple  # biquad coefficients (IMU_GYRO_CUTOFF)
    dgyro: Leaf  # AlphaFilter weight of the D-term (IMU_DGYRO_CUTOFF; 1: off)
    gyro_on: Leaf
    yaw_alpha: Leaf  # MC_YAW_TQ_CUTOFF's AlphaFilter weight
    effectiveness: Leaf  # (4, n) FRD
    scale: Leaf  # (4,) PX4's normalisation
    mix: Leaf  # (n, 4) healthy mix


@pytree_dataclass
class PX4Memory:
    gyro: tuple  # per axis (d1, d2) of the gyro low-pass
    dgyro: tuple  # per axis: the D-term low-pass's output (3)
    last_rates: tuple  # low-passed gyro of the previous step (3)
    integral: Leaf  # (3,) rate integrators (normalised torque)
    yaw_torque: Leaf  # low-passed yaw torque
    saturation: Leaf  # (3,) allocator feedback of the last step (+1 / −1 / 0)


FLU_TO_FRD = np.array([1.0, -1.0, -1.0])  # x forward: y and z flip between the frames


def _cutoff(f, dt):
    """A cutoff kept below Nyquist (0.45 / dt) and above 0; off where f <= 0."""
    return jnp.clip(jnp.asarray(f), 1e-3, 0.45 / dt)


@pytree_dataclass
class PX4:
    gains: PX4Gains
    airframe: Airframe | None = static_field(default=None)  # None: the model vehicle's
    thr_mdl_fac: float = static_field(default=0.0)  # THR_MDL_FAC: PX4's thrust model
    features: Features = static_field(default=Features())  # FDI: PX4's motor failure handling

    kind = "px4"

    @property
    def unused_gains(self) -> tuple[str, ...]:
        return self.features.unused_gains + OUTER_YAW

    def __post_init__(self):
        if not 0.0 <= self.thr_mdl_fac <= 1.0:
            raise ValueError(f"THR_MDL_FAC: must be >= 0 and <= 1, got {self.thr_mdl_fac}")

    def prepare(self, model: VehicleParams, dt) -> PX4Coefficients:
        g = self.gains
        frame = self.airframe
        if frame is not None and frame.n_rotors != model.n_rotors:
            raise ValueError(
                f"CA_ROTOR_COUNT: the px4 airframe has {frame.n_rotors} rotors, "
                f"the vehicle {model.n_rotors}"
            )
        e = (
            allocation.effectiveness(*vehicle_geometry(model))
            if frame is None
            else frame.effectiveness()
        )
        scale = allocation.scales(e)
        return PX4Coefficients(
            filters.butterworth(_cutoff(g.imu_gyro_cutoff, dt), dt),
            filters.alpha(jnp.asarray(g.imu_dgyro_cutoff), dt),
            jnp.asarray(g.imu_gyro_cutoff) > 0,
            filters.alpha(jnp.asarray(g.mc_yaw_tq_cutoff), dt),
            e,
            scale,
            allocation.mix(e, scale),
        )

    def init_memory(self, meas, cmd) -> PX4Memory:
        rates = tuple(meas.body_rates)
        zero = jnp.zeros_like(meas.altitude)
        # Filters start empty: hexajax's flights start at rest (zero body rates).
        empty = tuple((zero, zero) for _ in rates)
        return PX4Memory(
            empty,
            (zero,) * 3,
            (zero,) * 3,
            jnp.zeros(3, zero.dtype),
            zero,
            jnp.zeros(3, zero.dtype),
        )

    def attitude(self, mem: PX4Memory, k: PX4Coefficients, meas, cmd, dt):
        """(memory, (3,) roll/pitch/yaw torque, normalised, hexajax's body frame)."""
        g = self.gains
        raw = tuple(meas.body_rates)
        gyro, rates = [], []
        for axis in range(3):
            st, out = filters.biquad_step(k.gyro, mem.gyro[axis], raw[axis])
            gyro.append(st)
            rates.append(jnp.where(k.gyro_on, out, raw[axis]))
        # PX4 (VehicleAngularVelocity) differentiates the low-passed gyro and low-passes the
        # difference with a first-order AlphaFilter.
        accel = [
            mem.dgyro[axis]
            + k.dgyro * ((rates[axis] - mem.last_rates[axis]) / dt - mem.dgyro[axis])
            for axis in range(3)
        ]
        memory_rates, rate_vector, accel_vector = tuple(rates), jnp.stack(rates), jnp.stack(accel)
        q = tuple(euler_to_quat(jnp.stack(meas.euler)))
        qd = tuple(euler_to_quat(jnp.stack([cmd.roll, cmd.pitch, cmd.yaw])))
        p = jnp.stack([g.mc_roll_p, g.mc_pitch_p, g.mc_yaw_p])
        rate_max = jnp.radians(jnp.stack([g.mc_rollrate_max, g.mc_pitchrate_max, g.mc_yawrate_max]))
        rate_sp = rate_setpoint(q, qd, p, g.mc_yaw_weight, rate_max)
        kk = jnp.stack([g.mc_rollrate_k, g.mc_pitchrate_k, g.mc_yawrate_k])
        kp = kk * jnp.stack([g.mc_rollrate_p, g.mc_pitchrate_p, g.mc_yawrate_p])
        ki = kk * jnp.stack([g.mc_rollrate_i, g.mc_pitchrate_i, g.mc_yawrate_i])
        kd = kk * jnp.stack([g.mc_rollrate_d, g.mc_pitchrate_d, g.mc_yawrate_d])
        ff = jnp.stack([g.mc_rollrate_ff, g.mc_pitchrate_ff, g.mc_yawrate_ff])
        limit = jnp.stack([g.mc_rr_int_lim, g.mc_pr_int_lim, g.mc_yr_int_lim])
        torque = rate_torque(rate_sp, rate_vector, accel_vector, mem.integral, kp, kd, ff)
        integral = integrate(mem.integral, rate_sp - rate_vector, ki, limit, mem.saturation, dt)
        yaw = mem.yaw_torque + k.yaw_alpha * (torque[2] - mem.yaw_torque)
        torque = jnp.stack([torque[0], torque[1], yaw])
        memory = PX4Memory(tuple(gyro), tuple(accel), memory_rates, integral, yaw, mem.saturation)
        return memory, torque

    def heave_yaw(self, mem, meas, cmd, model: VehicleParams, dt):
        """hexajax's heave loop for PX4's altitude control; its thrust [N] normalised through
        the model's rotor curve (u of the output that gives it, through THR_MDL_FAC)."""
        mem, thrust, _ = heave_yaw(
            self.gains.outer, mem, meas, cmd, model.mass, model.gravity, model.inertia[2], dt
        )
        per_rotor = jnp.maximum(thrust, 0.0) / model.n_rotors
        speed = jnp.sqrt(per_rotor / model.thrust_coeff + 1e-12)
        lo, hi = model.rotor_speed_min, model.rotor_speed_max
        s = jnp.clip((speed - lo) / (hi - lo), 0.0, 1.0)
        f = self.thr_mdl_fac
        return mem, f * s * s + (1.0 - f) * s, jnp.zeros_like(thrust)

    def allocate(
        self,
        alloc,
        mem: PX4Memory,
        k: PX4Coefficients,
        thrust,
        roll,
        pitch,
        yaw,
        model: VehicleParams,
        off=None,
    ):
        """(rotor speed commands (n-tuple) [rad/s], saturated, memory with the allocator's
        saturation feedback). ``off``: rotors the fault detector isolated (PX4 removes the
        first of them)."""
        del alloc
        e, m = k.effectiveness, k.mix
        if off is not None:
            e = allocation.without_first_failed(e, jnp.stack(list(off)))
            m = allocation.mix(e, k.scale)
        torque = jnp.stack([roll, pitch, yaw]) * FLU_TO_FRD
        result = allocation.allocate(m, e, k.scale, torque, -thrust)
        f = self.thr_mdl_fac
        u = result.outputs
        if f > 0:  # PX4's thrust model: the signal s whose thrust share is u
            # (kept off 0 inside the root: at f = 1 a rotor at 0 would have an infinite slope)
            root = jnp.sqrt(jnp.maximum((1.0 - f) ** 2 + 4.0 * f * u, 1e-12))
            s: Leaf = (root - (1.0 - f)) / (2.0 * f)
        else:
            s = u
        lo, hi = model.rotor_speed_min, model.rotor_speed_max
        speed = lo + s * (hi - lo)
        feedback = allocation.saturation_signs(result.unallocated) * FLU_TO_FRD
        mem = dataclasses.replace(mem, saturation=feedback)
        return tuple(speed[i] for i in range(speed.shape[0])), result.saturated, mem

    def record(self, mem: PX4Memory, demand) -> PX4Memory:
        return mem


__all__ = ["Airframe", "PX4", "PX4Coefficients", "PX4Memory", "vehicle_geometry"]
