"""The Typhoon H480 hexacopter of PX4's simulation (PX4-SITL_gazebo-classic,
``models/typhoon_h480/typhoon_h480.sdf.jinja``) as a hexajax vehicle, with PX4's airframe for
it (``ROMFS/px4fmu_common/init.d-posix/airframes/6011_gazebo-classic_typhoon_h480``).
docs/px4.md lists every number with its source line.

Rigid body: every link of the SDF is lumped into one rigid body (the gimbal and landing-gear
joints hold still in hover; the rotors' own spin enters as their angular momentum): the mass is
the sum, the inertia the sum of the links' inertias about the common centre of gravity (parallel
axes; the small products of inertia are dropped, hexajax's inertia is diagonal). Rotor hubs sit
at the SDF's positions (a regular hexagon within 0.1 % in radius and 0.5° in angle: hexajax
flies the mean radius at the exact angles).
"""

from __future__ import annotations

import numpy as np

from hexajax.vehicle import VehicleParams

# (mass [kg], centre of mass (x, y, z) [m] in the model frame (x forward, y left, z up),
#  diagonal inertia (ixx, iyy, izz) [kg m²] about it, yaw of the link [rad]), from the SDF.
LINKS = {
    "base_link": (2.02, (0.001005, 0.0, -0.0090035), (0.011, 0.015, 0.021), 0.0),
    "cgo3_mount_link": (0.1, (-0.041, 0.0, -0.162), (0.001, 0.001, 0.001), 0.0),
    "cgo3_vertical_arm_link": (0.1, (-0.041, 0.0, -0.162), (0.001, 0.001, 0.001), 0.0),
    "cgo3_horizontal_arm_link": (0.1, (-0.041, 0.0, -0.081), (0.001, 0.001, 0.001), 0.0),
    "cgo3_camera_link": (0.1, (-0.041, 0.0, -0.162), (0.001, 0.001, 0.001), 0.0),
    "left_leg": (0.1, (0.0, -0.14314, -0.207252), (0.001, 0.001, 0.001), 0.0),
    "right_leg": (0.1, (0.0, 0.14314, -0.207252), (0.001, 0.001, 0.001), 0.0),
    "imu_link": (0.015, (0.0, 0.0, 0.0), (1e-5, 1e-5, 1e-5), 0.0),
}
# Rotors in PX4's motor order (SDF rotor_i is PX4 motor i + 1): hub (x, y, z) [m], turning
# direction (cw: hexajax spin sign +1), link yaw [rad].
ROTORS = (
    ((-0.00187896, -0.242705, 0.0822169), "cw", -2.09439510239),
    ((-0.00187896, 0.242705, 0.0822169), "ccw", 0.0),
    ((0.211396, 0.119762, 0.082219), "cw", 0.0),
    ((-0.209396, -0.122762, 0.082219), "ccw", 2.09439510239),
    ((0.211396, -0.119762, 0.082219), "ccw", -2.09439510239),
    ((-0.209396, 0.122762, 0.082219), "cw", 2.09439510239),
)
ROTOR_MASS = 0.005  # [kg]
ROTOR_INERTIA = (9.75e-07, 0.000273104, 0.000274004)  # ixx, iyy, izz [kg m²]
# Motor plugin (libgazebo_motor_model), the same for all six rotors:
MOTOR_CONSTANT = 8.54858e-06  # thrust / Ω² [N s²]
MOMENT_CONSTANT = 0.06  # reaction torque / thrust [m]
TIME_CONSTANT_UP = 0.0125  # [s]
TIME_CONSTANT_DOWN = 0.025  # [s]
MAX_ROT_VELOCITY = 1500.0  # [rad/s]
ROTOR_DRAG_COEFFICIENT = 0.000806428  # [N per (rad/s · m/s)]
ROLLING_MOMENT_COEFFICIENT = 1e-06
# Gazebo spins the rotor link at Ω / rotorVelocitySlowdownSim: its angular momentum is izz Ω / 10.
ROTOR_VELOCITY_SLOWDOWN = 10.0
# mavlink_interface: the commanded speed is 1500 u + 100 rad/s (zero_position_armed) for an
# output u ∈ [0, 1]; hexajax maps u linearly from rotor_speed_min to rotor_speed_max.
ZERO_POSITION_ARMED = 100.0  # [rad/s]

# PX4's airframe 6011 (rc.mc_defaults plus these): CA_ROTOR{i}_PX/PY/KM and the gains it sets.
AIRFRAME_PARAMS = {
    "CA_ROTOR_COUNT": 6,
    "CA_ROTOR0_PX": 0.0,
    "CA_ROTOR0_PY": 1.0,
    "CA_ROTOR0_KM": -0.05,
    "CA_ROTOR1_PX": 0.0,
    "CA_ROTOR1_PY": -1.0,
    "CA_ROTOR1_KM": 0.05,
    "CA_ROTOR2_PX": 0.866025,
    "CA_ROTOR2_PY": -0.5,
    "CA_ROTOR2_KM": -0.05,
    "CA_ROTOR3_PX": -0.866025,
    "CA_ROTOR3_PY": 0.5,
    "CA_ROTOR3_KM": 0.05,
    "CA_ROTOR4_PX": 0.866025,
    "CA_ROTOR4_PY": 0.5,
    "CA_ROTOR4_KM": 0.05,
    "CA_ROTOR5_PX": -0.866025,
    "CA_ROTOR5_PY": -0.5,
    "CA_ROTOR5_KM": -0.05,
    "MC_ROLL_P": 9.0,
    "MC_PITCH_P": 9.0,
    "MC_ROLLRATE_P": 0.08,
    "MC_ROLLRATE_I": 0.04,
    "MC_ROLLRATE_D": 0.001,
    "MC_PITCHRATE_P": 0.08,
    "MC_PITCHRATE_I": 0.04,
    "MC_PITCHRATE_D": 0.001,
}


def _rot_z(yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rigid_body() -> tuple[float, np.ndarray, np.ndarray]:
    """(mass [kg], centre of gravity (3,) [m], inertia (3, 3) about it [kg m²]) of all links."""
    bodies = [(m, np.array(c), np.diag(i), yaw) for m, c, i, yaw in LINKS.values()]
    bodies += [(ROTOR_MASS, np.array(p), np.diag(ROTOR_INERTIA), yaw) for p, _, yaw in ROTORS]
    mass = sum(b[0] for b in bodies)
    cg = sum(b[0] * b[1] for b in bodies) / mass
    inertia = np.zeros((3, 3))
    for m, c, i, yaw in bodies:
        r = _rot_z(yaw)
        d = c - cg
        inertia += r @ i @ r.T + m * (d @ d * np.eye(3) - np.outer(d, d))
    return float(mass), np.asarray(cg), inertia


def typhoon_h480() -> VehicleParams:
    """The Typhoon H480 of PX4's SITL as a hexajax vehicle (rotors in PX4's motor order)."""
    mass, cg, inertia = rigid_body()
    hubs = np.array([p for p, _, _ in ROTORS]) - cg
    angles = np.arctan2(hubs[:, 1], hubs[:, 0])
    signs = np.array([1.0 if d == "cw" else -1.0 for _, d, _ in ROTORS])
    return VehicleParams(
        mass=mass,
        inertia=np.diag(inertia).copy(),
        arm_length=float(np.mean(np.hypot(hubs[:, 0], hubs[:, 1]))),
        rotor_hub_height=float(np.mean(hubs[:, 2])),
        thrust_coeff=MOTOR_CONSTANT,
        moment_coeff=MOMENT_CONSTANT * MOTOR_CONSTANT,
        rotor_inertia=ROTOR_INERTIA[2] / ROTOR_VELOCITY_SLOWDOWN,
        motor_bandwidth=1.0 / TIME_CONSTANT_UP,
        motor_spin_down_ratio=TIME_CONSTANT_UP / TIME_CONSTANT_DOWN,
        rotor_speed_min=ZERO_POSITION_ARMED,
        rotor_speed_max=MAX_ROT_VELOCITY,
        arm_angles=angles,
        spin_signs=signs,
        rotor_drag_coeff=ROTOR_DRAG_COEFFICIENT,
        rolling_moment_coeff=ROLLING_MOMENT_COEFFICIENT,
    )


def px4_controller():
    """The px4 controller as PX4's SITL flies the Typhoon: PX4's defaults with airframe 6011's
    gains and rotor geometry."""
    from hexajax.px4.params import from_values

    return from_values(AIRFRAME_PARAMS, "typhoon_h480", "airframe 6011")[0]
