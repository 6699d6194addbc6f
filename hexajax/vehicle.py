"""Vehicle parameters and the control-effectiveness matrix Γ (eq. 9)."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from hexajax.layout import custom_layout, layout
from hexajax.pytree import Leaf, Scalar, pytree_dataclass


@pytree_dataclass
class VehicleParams:
    """Physical parameters of a multirotor (all traced leaves: vmappable, differentiable).

    Default values: AscTec Firefly class hexacopter as modelled in RotorS, on the paper's PNPNPN
    layout, with ``rotor_speed_max`` raised from 838 to 937 rad/s so that T/W = 3.0
    (docs/physics.md §3: the paper's F1+F1+F2 sequence needs T/W ≥ 2.4 to hover with yaw given up).
    """

    mass: float = 1.53  # [kg]
    inertia: Leaf = dataclasses.field(
        default_factory=lambda: np.array([0.0347563, 0.0458929, 0.0977])
    )  # (3,) principal inertia Ixx, Iyy, Izz [kg m²]
    arm_length: float = 0.215  # [m]
    rotor_hub_height: float = 0.037  # rotor hubs above the CG [m]
    thrust_coeff: float = 8.54858e-6  # b: rotor thrust = b Ω² [N s²]
    moment_coeff: float = 1.3678e-7  # d: reaction torque = d Ω² [N m s²]
    rotor_inertia: float = 4.3e-6  # J_r [kg m²]
    motor_bandwidth: float = 20.0  # first-order lag on rotor speed [rad/s]
    rotor_speed_min: float = 0.0  # [rad/s]
    rotor_speed_max: float = 937.0  # [rad/s]
    gravity: float = 9.81  # [m/s²]
    arm_angles: Leaf = dataclasses.field(default_factory=lambda: layout("PNPNPN")[0])
    spin_signs: Leaf = dataclasses.field(default_factory=lambda: layout("PNPNPN")[1])
    # Aerodynamics (docs/physics.md §4); all act through the air-relative velocity.
    rotor_drag_coeff: float = 8.06428e-5  # H-force c_D [N per (rad/s · m/s)]
    rolling_moment_coeff: float = 1e-6  # c_R [N m per (rad/s · m/s)]
    body_drag_coeff: float = 1.0  # C_D of the airframe [-]
    body_area: float = 0.03  # reference area of the airframe [m²]
    air_density: float = 1.225  # ρ [kg/m³]
    # Optional rotor and motor terms of peer models (docs/physics.md §2, §4); these defaults
    # switch them off. Rotor curves: thrust b Ω|Ω| + k₁ Ω, reaction torque s (d Ω|Ω| + d₁ Ω).
    thrust_coeff_linear: float = 0.0  # k₁ [N s]
    moment_coeff_linear: float = 0.0  # d₁ [N m s]
    # k_z: axial force −k_z |Ω| v_z at each hub [N per (rad/s · m/s)]
    inflow_drag_coeff: float = 0.0
    # Motor: dΩ/dt = λ (c − Ω) + κ (c|c| − Ω|Ω|), λ = motor_bandwidth while spinning up and
    # motor_bandwidth × motor_spin_down_ratio while spinning down; κ = motor_quadratic_up/_down.
    motor_spin_down_ratio: float = 1.0  # [-]
    motor_quadratic_up: float = 0.0  # [1/rad]
    motor_quadratic_down: float = 0.0  # [1/rad]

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
