"""Vehicle parameters and the control-effectiveness matrix Γ (eq. 9)."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from hexajax.fields import declared
from hexajax.layout import custom_layout, layout
from hexajax.pytree import Leaf, Scalar, pytree_dataclass

# Physical bounds of a [vehicle] (hexajax.config reads them from these declarations): within a
# factor of VEHICLE_RANGE of the default vehicle (a 15 g to 150 kg multirotor), except where
# physics gives a narrower range. Values outside are typing errors (gravity 1e30) that would
# otherwise fly as a frozen, "successful" flight.
VEHICLE_RANGE = 100.0
INERTIA_MIN = 1e-7  # [kg m²] a 10 g vehicle's


def _rounded(x: float) -> float:
    return float(f"{x:.6g}")  # 1.53 / 100 is 0.0153, not ...0001


def _scaled(default: float, unit: str, doc: str = "", lo: float | None = None):
    """A quantity within a factor of VEHICLE_RANGE of the default vehicle's (``lo``: a lower
    bound of its own, 0 for a term that may be off)."""
    low = _rounded(default / VEHICLE_RANGE) if lo is None else lo
    return declared(default, low, _rounded(default * VEHICLE_RANGE), unit, doc)


@pytree_dataclass
class VehicleParams:
    """Physical parameters of a multirotor (all traced leaves: vmappable, differentiable).

    Default values: AscTec Firefly class hexacopter as modelled in RotorS, on the paper's PNPNPN
    layout, with ``rotor_speed_max`` raised from 838 to 937 rad/s so that T/W = 3.0
    (docs/physics.md §3: the paper's F1+F1+F2 sequence needs T/W ≥ 2.4 to hover with yaw given up).
    """

    mass: float = _scaled(1.53, "kg", "mass")
    inertia: Leaf = declared(
        None,
        INERTIA_MIN,
        _rounded(0.0977 * VEHICLE_RANGE),
        "kg m²",
        "(3,) principal inertia [Ixx, Iyy, Izz]",
        length=3,
        factory=lambda: np.array([0.0347563, 0.0458929, 0.0977]),
    )
    arm_length: float = _scaled(0.215, "m", "arm length")
    rotor_hub_height: float = declared(0.037, -1.0, 1.0, "m", "rotor hubs above the CG")
    # Rotor constants and inertias scale with size faster than the mass: a 27 g Crazyflie has
    # b ≈ 2e-8 N s² and I ≈ 1.5e-5 kg m², beyond a factor of 100.
    thrust_coeff: float = declared(8.54858e-6, 1e-10, 1e-3, "N s²", "b: rotor thrust = b Ω²")
    moment_coeff: float = declared(1.3678e-7, 1e-13, 1e-4, "N m s²", "d: reaction torque = d Ω²")
    rotor_inertia: float = declared(4.3e-6, 1e-11, 0.1, "kg m²", "J_r")
    motor_bandwidth: float = _scaled(20.0, "rad/s", "first-order lag on rotor speed")
    rotor_speed_min: float = declared(0.0, 0.0, _rounded(937.0 * VEHICLE_RANGE), "rad/s", "idle")
    rotor_speed_max: float = _scaled(937.0, "rad/s", "full throttle")
    gravity: float = declared(9.81, 0.1, 100.0, "m/s²", "gravitational acceleration")
    arm_angles: Leaf = dataclasses.field(default_factory=lambda: layout("PNPNPN")[0])
    spin_signs: Leaf = dataclasses.field(default_factory=lambda: layout("PNPNPN")[1])
    # Aerodynamics (docs/physics.md §4); all act through the air-relative velocity.
    rotor_drag_coeff: float = _scaled(8.06428e-5, "N per (rad/s · m/s)", "H-force c_D", 0.0)
    rolling_moment_coeff: float = _scaled(1e-6, "N m per (rad/s · m/s)", "c_R", 0.0)
    body_drag_coeff: float = _scaled(1.0, "-", "C_D of the airframe", 0.0)
    body_area: float = _scaled(0.03, "m²", "reference area of the airframe")
    air_density: float = declared(1.225, 0.01, 10.0, "kg/m³", "ρ")
    # Optional rotor and motor terms of peer models (docs/physics.md §2, §4); these defaults
    # switch them off (ranges of their own). Rotor curves: thrust b Ω|Ω| + k₁ Ω, reaction
    # torque s (d Ω|Ω| + d₁ Ω).
    thrust_coeff_linear: float = declared(0.0, -1.0, 1.0, "N s", "k₁")
    moment_coeff_linear: float = declared(0.0, -0.1, 0.1, "N m s", "d₁")
    inflow_drag_coeff: float = declared(
        0.0, 0.0, 0.01, "N per (rad/s · m/s)", "k_z: axial force −k_z |Ω| v_z at each hub"
    )
    # Motor: dΩ/dt = λ (c − Ω) + κ (c|c| − Ω|Ω|), λ = motor_bandwidth while spinning up and
    # motor_bandwidth × motor_spin_down_ratio while spinning down; κ = motor_quadratic_up/_down.
    motor_spin_down_ratio: float = declared(1.0, 0.0, 100.0, "-", "spin-down / spin-up lag")
    motor_quadratic_up: float = declared(0.0, 0.0, 1.0, "1/rad", "κ spinning up")
    motor_quadratic_down: float = declared(0.0, 0.0, 1.0, "1/rad", "κ spinning down")

    @classmethod
    def default(cls, layout_name: str = "PNPNPN") -> VehicleParams:
        angles, signs = layout(layout_name)
        return cls(arm_angles=angles, spin_signs=signs)

    @classmethod
    def with_layout(cls, arm_angles_deg, spin_signs, **kwargs) -> VehicleParams:
        angles, signs = custom_layout(arm_angles_deg, spin_signs)
        return cls(arm_angles=angles, spin_signs=signs, **kwargs)

    def without_drag(self) -> VehicleParams:
        """A copy with every aerodynamic term switched off."""
        return dataclasses.replace(
            self,
            rotor_drag_coeff=0.0,
            rolling_moment_coeff=0.0,
            body_drag_coeff=0.0,
            inflow_drag_coeff=0.0,
        )

    def replace(self, **changes) -> VehicleParams:
        return dataclasses.replace(self, **changes)

    @property
    def n_rotors(self) -> int:
        return int(np.shape(self.arm_angles)[0])

    def rotor_positions(self) -> jnp.ndarray:
        """(n, 3) rotor hub positions in the body frame [m]."""
        a = jnp.asarray(self.arm_angles)
        return jnp.stack(
            [
                self.arm_length * jnp.cos(a),
                self.arm_length * jnp.sin(a),
                jnp.full_like(a, self.rotor_hub_height),
            ],
            axis=-1,
        )

    def hover_rotor_speed(self) -> jnp.ndarray:
        """Rotor speed [rad/s] at which all rotors together carry the weight (on the full thrust
        curve b Ω² + k₁ Ω)."""
        weight, n = self.mass * self.gravity, self.n_rotors
        b, k1 = self.thrust_coeff, self.thrust_coeff_linear
        quadratic = jnp.sqrt(weight / (n * b))
        curve = (jnp.sqrt(k1 * k1 + 4.0 * b * weight / n) - k1) / (2.0 * b)
        return jnp.where(k1 == 0.0, quadratic, curve)

    def max_rotor_thrust(self) -> Scalar:
        """Thrust of one rotor at ``rotor_speed_max`` [N]."""
        top = self.rotor_speed_max
        return self.thrust_coeff * top**2 + self.thrust_coeff_linear * top

    def thrust_to_weight(self) -> Scalar:
        return self.n_rotors * self.max_rotor_thrust() / (self.mass * self.gravity)

    def max_motor_rate(self) -> jnp.ndarray:
        """The fastest rate [1/s] of the linearised motor dynamics over the speed range."""
        top = 2.0 * self.rotor_speed_max
        up = self.motor_bandwidth + self.motor_quadratic_up * top
        down = self.motor_bandwidth * self.motor_spin_down_ratio + self.motor_quadratic_down * top
        return jnp.maximum(up, down)


def effectiveness_matrix(vehicle: VehicleParams) -> jnp.ndarray:
    """Γ (4, n): [T, τ_φ, τ_θ, τ_ψ] = Γ Ω² (eq. 9), thrust [N] and body moments [N m].

    Row 2 is the roll moment ``Σ y_i b Ω_i²``, row 3 the pitch moment ``−Σ x_i b Ω_i²``; the hub
    height does not enter since the thrust is along body z.
    """
    a = jnp.asarray(vehicle.arm_angles)
    b, lb = vehicle.thrust_coeff, vehicle.arm_length * vehicle.thrust_coeff
    return jnp.stack(
        [
            jnp.full_like(a, b),
            lb * jnp.sin(a),
            -lb * jnp.cos(a),
            vehicle.moment_coeff * jnp.asarray(vehicle.spin_signs),
        ]
    )
