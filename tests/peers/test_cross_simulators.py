"""hexajax against two independent simulators: crazyflow 0.4.0 (``first_principles`` dynamics)
and rotorpy 3.0.0 (``Multirotor``), flown open loop on the same rotor-speed schedules.

The peers are references, not dependencies: they pin their own jax, so they live in a venv of
their own (``scripts/test_peers.sh``, run by CI). In the main suite this module is skipped;
with ``HEXAJAX_PEERS=required`` (as the peer script sets) a missing peer is a failure.

Each test maps the peer's own vehicle into a 4-rotor hexajax ``VehicleParams`` (arm angles,
spin signs, curves, motor, drag) and compares body rates, attitude and position in float64:

- crazyflow: its model's derivative integrated by the same RK4 at the same dt with the same
  zero-order-held commands, so the two agree to rounding when the models are the same; checked
  with rotor inertia on (gyroscopic torque, spin-up reaction), its shipped polynomial thrust and
  torque curves and its asymmetric, quadratic spin-down motor.
- rotorpy: its own integrator (``solve_ivp`` RK45 at rtol 1e-10) against hexajax's RK4 at 1 ms,
  so the two agree to hexajax's integration error; drag off, drag on (rotor H-force, inflow
  drag k_z, parasitic drag) from a 3.7 m/s start, asymmetric inertia on irregular arms.
"""

import math
import os

import jax.numpy as jnp
import numpy as np
import pytest

import hexajax as hj


def _peer(module: str):
    if os.environ.get("HEXAJAX_PEERS") == "required":
        return __import__(module, fromlist=["_"])
    return pytest.importorskip(module, reason="peer simulators: scripts/test_peers.sh")


RPM = 60.0 / (2.0 * math.pi)  # rpm per rad/s


def _attitude_error_deg(q_a, q_b) -> np.ndarray:
    """Angle between two attitude histories given as (n, 3, 3) rotation matrices [deg]:
    ‖R_a − R_b‖_F = 2√2 sin(θ/2), exact to rounding for small angles (arccos of the trace is
    not: it resolves no better than ~1e-8 rad)."""
    chord = np.linalg.norm(np.asarray(q_a) - np.asarray(q_b), axis=(1, 2)) / (2.0 * math.sqrt(2.0))
    return np.degrees(2.0 * np.arcsin(np.clip(chord, 0.0, 1.0)))


def _matrices_wxyz(q) -> np.ndarray:
    from hexajax.rotation import quat_to_matrix

    return np.asarray([np.asarray(quat_to_matrix(jnp.asarray(x))) for x in np.asarray(q)])


def _matrices_xyzw(q) -> np.ndarray:
    q = np.asarray(q)
    return _matrices_wxyz(np.concatenate([q[:, 3:], q[:, :3]], axis=1))


def _layout(positions, spin_signs):
    """Arm angles [deg] and the common arm length of rotor positions (n, 2) [m]."""
    positions = np.asarray(positions, float)
    lengths = np.hypot(positions[:, 0], positions[:, 1])
    np.testing.assert_allclose(lengths, lengths[0], rtol=1e-12)  # hexajax: one arm length
    angles = np.degrees(np.arctan2(positions[:, 1], positions[:, 0]))
    return angles, lengths[0], spin_signs


def _schedule(hover, n, dt, spin_signs, positions, yaw=0.08, roll=0.06, brake=None):
    """Rotor speeds (n, 4): a sustained yaw differential and a roll doublet, optionally one rotor
    braked to ``brake`` × hover in the middle (a spin-down transient)."""
    t = np.arange(n) * dt
    signs = np.asarray(spin_signs, float)
    side = np.sign(np.asarray(positions)[:, 1])  # +y rotors raise roll
    doublet = np.where(t < 0.4, 0.0, np.where(t < 0.9, 1.0, np.where(t < 1.4, -1.0, 0.0)))
    cmd = hover * (
        1.0 + yaw * signs[None, :] * (t[:, None] > 0.1) + roll * doublet[:, None] * side[None, :]
    )
    if brake is not None:
        cmd[(t > 1.5) & (t < 1.8), 0] = brake * hover
    return cmd


def _rk4(f, x, dt):
    k1 = f(x)
    k2 = f(x + 0.5 * dt * k1)
    k3 = f(x + 0.5 * dt * k2)
    k4 = f(x + dt * k3)
    return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


# --- crazyflow ---------------------------------------------------------------------------------


def _crazyflow_params(drone: str, prop_inertia=None):
    _peer("crazyflow")
    from crazyflow.dynamics.core import load_fn_params
    from crazyflow.dynamics.first_principles.dynamics import dynamics

    p = {k: np.asarray(v, np.float64) for k, v in load_fn_params(dynamics, drone).items()}
    p["drag_matrix"] = np.zeros((3, 3))  # a linear body drag hexajax does not model
    if prop_inertia is not None:
        p["prop_inertia"] = np.float64(prop_inertia)
    return dynamics, p


def _crazyflow_vehicle(p) -> hj.VehicleParams:
    """crazyflow's parameters (rpm units, mixing matrix) as a hexajax vehicle (rad/s, arms)."""
    mix, arm = p["mixing_matrix"], float(p["L"])
    positions = np.stack([-mix[1] * arm, mix[0] * arm], axis=1)  # τ_x = Σ y f, τ_y = −Σ x f
    angles, length, signs = _layout(positions, mix[2])
    k0, k1, k2 = p["rpm2thrust"]
    t0, t1, t2 = p["rpm2torque"]
    assert k0 == 0.0 and t0 == 0.0  # hexajax's curves have no constant term
    up_lin, up_quad, down_lin, down_quad = p["rotor_dyn_coef"]
    return hj.VehicleParams.with_layout(
        angles,
        signs,
        mass=float(p["mass"]),
        inertia=np.diag(p["J"]),
        arm_length=length,
        rotor_hub_height=0.0,
        thrust_coeff=k2 * RPM**2,
        thrust_coeff_linear=k1 * RPM,
        moment_coeff=t2 * RPM**2,
        moment_coeff_linear=t1 * RPM,
        rotor_inertia=float(p["prop_inertia"]),
        motor_bandwidth=up_lin,
        motor_spin_down_ratio=down_lin / up_lin,
        motor_quadratic_up=up_quad * RPM,
        motor_quadratic_down=down_quad * RPM,
        rotor_speed_min=0.0,
        rotor_speed_max=4000.0,
        gravity=-float(p["gravity_vec"][2]),
        rotor_drag_coeff=0.0,
        rolling_moment_coeff=0.0,
        body_drag_coeff=0.0,
    )


def _fly_crazyflow(dynamics, p, cmd_rad, dt, rotor0_rad):
    """crazyflow's derivative, RK4 with held commands, quaternion renormalised after each step
    (as hexajax does). State: pos, quat (xyzw), vel, ang_vel, rotor_vel [rpm]."""
    params = {k: v for k, v in p.items()}
    sizes = (3, 4, 3, 3, 4)
    cuts = np.cumsum(sizes)[:-1]

    def deriv(x, cmd):
        pos, quat, vel, ang, rotor = np.split(x, cuts)
        out = dynamics(pos, quat, vel, ang, cmd, rotor, **params)
        return np.concatenate([np.asarray(o, np.float64) for o in out])

    x = np.concatenate([np.zeros(3), [0.0, 0.0, 0.0, 1.0], np.zeros(6), rotor0_rad * RPM])
    states = []
    for cmd in cmd_rad * RPM:
        states.append(x)
        x = _rk4(lambda s, c=cmd: deriv(s, c), x, dt)
        x[3:7] /= np.linalg.norm(x[3:7])
    states = np.asarray(states)
    return {
        "position": states[:, 0:3],
        "attitude": _matrices_xyzw(states[:, 3:7]),
        "body_rates": states[:, 10:13],
        "rotor_speed": states[:, 13:17] / RPM,
    }


def _fly_hexajax(vehicle, cmd_rad, dt, rotor0_rad, velocity=(0.0, 0.0, 0.0)):
    s0 = hj.initial_state(vehicle, velocity=velocity, rotor_speed=jnp.asarray(rotor0_rad))
    traj = hj.simulate_open_loop(vehicle, jnp.asarray(cmd_rad), dt, initial_state=s0)
    return {
        "position": np.asarray(traj.position),
        "attitude": _matrices_wxyz(traj.quaternion),
        "body_rates": np.asarray(traj.body_rates),
        "rotor_speed": np.asarray(traj.rotor_speed),
    }


def _compare(a, b, rates, attitude_deg, position):
    worst = {
        "body_rates": np.max(np.abs(a["body_rates"] - b["body_rates"])),
        "attitude_deg": np.max(_attitude_error_deg(a["attitude"], b["attitude"])),
        "position": np.max(np.abs(a["position"] - b["position"])),
    }
    print(f"largest differences: {worst}")  # shown with pytest -s (the closing notes' figures)
    assert worst["body_rates"] <= rates, worst
    assert worst["attitude_deg"] <= attitude_deg, worst
    assert worst["position"] <= position, worst
    return worst


@pytest.mark.parametrize(
    "drone, prop_inertia, brake",
    [
        ("cf2x_L250", None, None),  # shipped: polynomial curves, quadratic spin-down, J_r
        ("cf21B_500", None, 0.5),  # all four motor coefficients, a braked rotor
        ("cf2x_L250", 1e-6, 0.3),  # 30× the prop inertia: the rotor terms dominate
    ],
)
def test_crazyflow_yaw_differential_and_roll_doublet(drone, prop_inertia, brake):
    dynamics, p = _crazyflow_params(drone, prop_inertia)
    vehicle = _crazyflow_vehicle(p)
    dt, n = 0.01, 200
    hover = float(vehicle.hover_rotor_speed())
    positions = np.asarray(vehicle.rotor_positions())[:, :2]
    cmd = _schedule(hover, n, dt, vehicle.spin_signs, positions, brake=brake)
    rotor0 = np.full(4, hover)
    peer = _fly_crazyflow(dynamics, p, cmd, dt, rotor0)
    ours = _fly_hexajax(vehicle, cmd, dt, rotor0)
    assert np.max(np.abs(peer["body_rates"][:, 2])) > 0.5  # the yaw spin-up did happen
    np.testing.assert_allclose(ours["rotor_speed"], peer["rotor_speed"], rtol=1e-9)
    # The bar: ≤ 1e-6 rad/s and ≤ 1e-3° at dt = 10 ms RK4 (measured: 2e-13 rad/s, 2e-12°). The
    # position parts by up to 1.5e-4 m in 2 s, and by 1.7e-8 m at dt = 1 ms: RK4 truncation of
    # one detail, scipy's from_quat normalising the RK4 stage quaternion where hexajax rotates by
    # it as it is (docs/physics.md §2).
    _compare(ours, peer, rates=1e-6, attitude_deg=1e-3, position=1e-3)


def test_crazyflow_catches_the_old_gyroscopic_sign():
    # The same flight with the gyroscopic torque and spin-up reaction of the previous model
    # (−J_r Ω_G (q, −p, 0), no J_r Ω̇) parts from crazyflow by far more than the bar: the
    # comparison has the power to see that error.
    dynamics, p = _crazyflow_params("cf2x_L250", 1e-6)
    vehicle = _crazyflow_vehicle(p)
    dt, n = 0.01, 200
    hover = float(vehicle.hover_rotor_speed())
    cmd = _schedule(hover, n, dt, vehicle.spin_signs, np.asarray(vehicle.rotor_positions())[:, :2])
    flipped = dict(p, prop_inertia=-p["prop_inertia"])  # h → −h, and ḣ with it
    peer = _fly_crazyflow(dynamics, flipped, cmd, dt, np.full(4, hover))
    ours = _fly_hexajax(vehicle, cmd, dt, np.full(4, hover))
    assert np.max(np.abs(ours["body_rates"] - peer["body_rates"])) > 1e-2


# --- rotorpy -----------------------------------------------------------------------------------


def _rotorpy_params(asymmetric=False, drag=True):
    _peer("rotorpy")
    from rotorpy.vehicles.crazyflie_params import quad_params

    q = dict(quad_params)
    if asymmetric:  # irregular arms at one length, and a body with three different inertias
        d = np.linalg.norm(quad_params["rotor_pos"]["r1"])
        # 85° and 95° between arms; opposite pairs, so equal speeds still trim roll and pitch.
        angles = np.radians([35.0, -50.0, -145.0, 130.0])
        q["rotor_pos"] = {
            f"r{i + 1}": d * np.array([np.cos(a), np.sin(a), 0.0]) for i, a in enumerate(angles)
        }
        q["Ixx"], q["Iyy"], q["Izz"] = 1.2e-5, 1.7e-5, 3.1e-5
    if drag:
        q["c_Dx"] = q["c_Dy"] = q["c_Dz"] = 2e-4  # parasitic drag, isotropic as hexajax's
    else:
        q["k_d"] = q["k_z"] = 0.0
    q["k_flap"] = q["k_h"] = 0.0  # terms hexajax does not model
    return q


def _rotorpy_vehicle(q, drag=True) -> hj.VehicleParams:
    positions = np.array([q["rotor_pos"][f"r{i + 1}"][:2] for i in range(4)])
    angles, length, signs = _layout(positions, q["rotor_directions"])
    return hj.VehicleParams.with_layout(
        angles,
        signs,
        mass=q["mass"],
        inertia=np.array([q["Ixx"], q["Iyy"], q["Izz"]]),
        arm_length=length,
        rotor_hub_height=0.0,
        thrust_coeff=q["k_eta"],
        moment_coeff=q["k_m"],
        rotor_inertia=0.0,
        motor_bandwidth=1.0 / q["tau_m"],
        rotor_speed_min=q["rotor_speed_min"],
        rotor_speed_max=q["rotor_speed_max"],
        gravity=9.81,
        rotor_drag_coeff=q["k_d"] if drag else 0.0,
        inflow_drag_coeff=q["k_z"] if drag else 0.0,
        rolling_moment_coeff=0.0,
        body_drag_coeff=1.0 if drag else 0.0,
        air_density=2.0,
        body_area=q["c_Dx"] if drag else 0.0,  # ½ ρ C_D A = rotorpy's c_D
    )


def _fly_rotorpy(q, cmd, dt, rotor0, velocity, aero):
    from rotorpy.vehicles.multirotor import Multirotor

    state = {
        "x": np.zeros(3),
        "v": np.asarray(velocity, float),
        "q": np.array([0, 0, 0, 1.0]),
        "w": np.zeros(3),
        "wind": np.zeros(3),
        "rotor_speeds": np.asarray(rotor0, float),
    }
    model = Multirotor(
        q,
        initial_state=state,
        control_abstraction="cmd_motor_speeds",
        aero=aero,
        integrator_kwargs={"method": "RK45", "rtol": 1e-10, "atol": 1e-12},
    )
    out = {"position": [], "quat": [], "body_rates": [], "rotor_speed": []}
    for c in cmd:
        out["position"].append(state["x"].copy())
        out["quat"].append(state["q"].copy())
        out["body_rates"].append(state["w"].copy())
        out["rotor_speed"].append(state["rotor_speeds"].copy())
        state = model.step(state, {"cmd_motor_speeds": c}, dt)
    out = {k: np.asarray(v) for k, v in out.items()}
    out["attitude"] = _matrices_xyzw(out.pop("quat"))
    return out


@pytest.mark.parametrize(
    "asymmetric, drag",
    [(False, False), (False, True), (True, True)],
    ids=["drag-off", "drag-on", "asymmetric-irregular-drag-on"],
)
def test_rotorpy_from_a_moving_start(asymmetric, drag):
    q = _rotorpy_params(asymmetric, drag)
    vehicle = _rotorpy_vehicle(q, drag)
    dt, n = 0.001, 2000
    hover = float(vehicle.hover_rotor_speed())
    positions = np.asarray(vehicle.rotor_positions())[:, :2]
    # Gentler differentials than crazyflow's: rotorpy's Crazyflie (small inertia) reaches
    # 100 rad/s yaw at 8 % and 270 rad/s roll with a rotor braked to 60 %, where RK4 at 1 ms is
    # no longer a reference (the difference falls 16× per halved step there: truncation).
    cmd = _schedule(hover, n, dt, vehicle.spin_signs, positions, yaw=0.01, roll=0.01, brake=0.9)
    velocity = (3.0, -2.0, 0.8)  # 3.7 m/s: the drag terms act from the first step
    peer = _fly_rotorpy(q, cmd, dt, np.full(4, hover), velocity, aero=drag)
    ours = _fly_hexajax(vehicle, cmd, dt, np.full(4, hover), velocity)
    # RK4 at 1 ms against RK45 at rtol 1e-10: integration error only.
    _compare(ours, peer, rates=1e-6, attitude_deg=1e-5, position=1e-7)
    if drag:  # and the drag mattered: without k_z the flights part visibly
        no_inflow = _fly_hexajax(
            vehicle.replace(inflow_drag_coeff=0.0), cmd, dt, np.full(4, hover), velocity
        )
        assert np.max(np.abs(no_inflow["position"] - peer["position"])) > 1e-3
