import jax
import jax.numpy as jnp
import numpy as np
import pytest

import hexajax as hj
from hexajax.rotation import quat_to_matrix

V = hj.VehicleParams.default()


def _derivative(state, rotor_speed, vehicle=V, wind=(0.0, 0.0, 0.0)):
    """Derivative with the rotors spinning (and commanded) at ``rotor_speed``."""
    state = hj.State(
        state.position,
        state.velocity,
        state.quaternion,
        state.body_rates,
        jnp.asarray(rotor_speed, float),
    )
    return hj.state_derivative(state, vehicle, jnp.asarray(rotor_speed), jnp.asarray(wind))


def test_hover_stays_put():
    hover = V.hover_rotor_speed()
    n = 1000  # 10 s at 0.01 s, drag on, no wind
    s0 = hj.initial_state(V, position=(0.0, 0.0, 10.0))
    traj = hj.simulate_open_loop(V, jnp.full((n, 6), hover), 0.01, initial_state=s0)
    drift = np.max(np.abs(np.asarray(traj.position) - np.array([0.0, 0.0, 10.0])))
    assert drift < 1e-6
    assert np.max(np.abs(traj.final_state.position - s0.position)) < 1e-6


def test_sign_conventions_tilt():
    hover = jnp.full(6, V.hover_rotor_speed())
    pitched = hj.initial_state(V, euler=(0.0, 0.1, 0.0))
    rolled = hj.initial_state(V, euler=(0.1, 0.0, 0.0))
    assert float(_derivative(pitched, hover).velocity[0]) > 0.1  # +θ → +x
    assert float(_derivative(rolled, hover).velocity[1]) < -0.1  # +φ → −y


def test_sign_conventions_rotors():
    hover = V.hover_rotor_speed()
    delta = jnp.array([-1.0, -1.0, 1.0, 1.0, 1.0, -1.0]) * 20.0  # raise 3,4,5 lower 1,2,6
    d = _derivative(hj.initial_state(V), hover + delta)
    assert float(d.body_rates[1]) > 1.0  # +pitch acceleration
    assert abs(float(d.body_rates[0])) < 1e-9
    roll = jnp.array([0.0, 1.0, 1.0, 0.0, -1.0, -1.0]) * 20.0  # raise 2,3 lower 5,6
    assert float(_derivative(hj.initial_state(V), hover + roll).body_rates[0]) > 1.0


def _spin_axis(vehicle, rotor):
    """The direction rotor ``rotor`` turns about (±ẑ), read off the model's own reaction torque:
    the torque on the body opposes the spin."""
    speed = jnp.zeros(vehicle.n_rotors).at[rotor].set(400.0)
    s = hj.initial_state(vehicle, rotor_speed=speed)
    reaction = float(_derivative(s, speed, vehicle.without_drag()).body_rates[2])
    return -np.sign(reaction)


def test_gyroscopic_term_is_minus_omega_cross_rotor_momentum():
    # Rotor 1 alone at 500 rad/s and q = 1: the body feels −ω × h with h = J_r Ω (spin axis) ẑ.
    v = V.without_drag()
    axis = _spin_axis(v, 0)
    assert axis == -1.0  # Γ's +d for rotor 1: it spins clockwise seen from above (docs §2)
    spin = jnp.array([500.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    s = hj.initial_state(v, body_rates=(0.0, 1.0, 0.0), rotor_speed=spin)
    h = np.array([0.0, 0.0, axis * v.rotor_inertia * 500.0])
    torque = -np.cross([0.0, 1.0, 0.0], h)
    d = _derivative(s, spin, v)
    assert float(d.body_rates[0]) == pytest.approx(torque[0] / v.inertia[0], rel=1e-12)
    assert torque[0] > 0  # +J_r Ω_G q: the opposite of the paper's eq. (3) as printed


def test_spin_up_reaction_torque():
    # Speeding rotor 2 up pushes the body the other way about z: J_r s_2 Ω̇_2 on top of the drag
    # torque s_2 d Ω².
    v = V.without_drag()
    hover = float(v.hover_rotor_speed())
    speed = jnp.full(6, hover)
    target = speed.at[1].add(100.0)
    s = hj.initial_state(v, rotor_speed=speed)
    d = hj.state_derivative(s, v, target, jnp.zeros(3))
    accel = float(d.rotor_speed[1])
    assert accel == pytest.approx(v.motor_bandwidth * 100.0)
    expected = v.rotor_inertia * float(v.spin_signs[1]) * accel / v.inertia[2]
    assert float(d.body_rates[2]) == pytest.approx(expected, rel=1e-9)


def test_body_and_rotors_conserve_angular_momentum_while_motors_spin_up():
    # Without aerodynamic torques the motors only exchange momentum between rotors and body:
    # R (I ω + h) stays constant, h from the spin directions the reaction torque implies. This
    # checks the gyroscopic sign and the spin-up reaction together.
    v = V.without_drag().replace(gravity=0.0, rotor_inertia=4e-4)
    axes = np.array([_spin_axis(v, i) for i in range(6)])
    v = v.replace(thrust_coeff=0.0, moment_coeff=0.0)
    n = 1500
    cmd = np.zeros((n, 6))
    cmd[:, [0, 2]] = 600.0  # a yaw differential spinning up, then rotor 2 on top
    cmd[500:, 1] = 300.0
    s0 = hj.initial_state(v, body_rates=(0.6, -0.4, 0.3), rotor_speed=jnp.zeros(6))
    traj = hj.simulate_open_loop(v, cmd, 0.001, initial_state=s0)
    inertia = np.asarray(v.inertia)

    def momentum(q, w, spin):
        h = np.array([0.0, 0.0, v.rotor_inertia * np.dot(axes, np.asarray(spin))])
        return np.asarray(quat_to_matrix(q)) @ (inertia * np.asarray(w) + h)

    l0 = momentum(traj.quaternion[0], traj.body_rates[0], traj.rotor_speed[0])
    f = traj.final_state
    l1 = momentum(f.quaternion, f.body_rates, f.rotor_speed)
    assert np.linalg.norm(np.asarray(f.body_rates) - np.asarray(traj.body_rates[0])) > 0.1
    assert np.max(np.abs(l1 - l0)) / np.linalg.norm(l0) < 1e-9


def test_rolling_moment_follows_the_spin_direction():
    # In edgewise flow the advancing blade's side lifts, so two rotors turning opposite ways roll
    # opposite ways: a symmetric PNPNPN vehicle feels no net rolling moment in pure translation.
    v = V.replace(rotor_drag_coeff=0.0, body_drag_coeff=0.0, rotor_hub_height=0.0)
    hover = jnp.full(6, v.hover_rotor_speed())
    d = _derivative(hj.initial_state(v), hover, v, wind=(5.0, 0.0, 0.0))
    assert abs(float(d.body_rates[0])) < 1e-12 and abs(float(d.body_rates[1])) < 1e-12
    one = jnp.zeros(6).at[1].set(500.0)  # rotor 2 (s = −1) turns counter-clockwise about +ẑ
    s = hj.initial_state(v, rotor_speed=one)
    moving = _derivative(s, one, v, wind=(-5.0, 0.0, 0.0)).body_rates[0]
    still = _derivative(s, one, v).body_rates[0]  # rotor 2's thrust moment alone
    # Moving +x through the air: the right side (−y) advances and lifts, rolling left (−p).
    expected = -v.rolling_moment_coeff * 500.0 * 5.0 / v.inertia[0]
    assert float(moving - still) == pytest.approx(expected, rel=1e-6)


def test_wind_produces_drag_force_along_the_wind():
    hover = jnp.full(6, V.hover_rotor_speed())
    d = _derivative(hj.initial_state(V), hover, wind=(5.0, 0.0, 0.0))
    assert float(d.velocity[0]) > 0.05
    calm = _derivative(hj.initial_state(V.without_drag()), hover, V.without_drag(), (5.0, 0, 0))
    assert float(calm.velocity[0]) == 0.0


def _free_spin(dt, duration=2.0, integrator="rk4"):
    v = V.without_drag().replace(gravity=0.0)
    n = int(round(duration / dt))
    s0 = hj.initial_state(v, body_rates=(1.0, 2.0, 0.5), rotor_speed=jnp.zeros(6))
    traj = hj.simulate_open_loop(v, jnp.zeros((n, 6)), dt, initial_state=s0, integrator=integrator)
    return v, traj


def test_torque_free_body_conserves_momentum_and_energy():
    v, traj = _free_spin(0.001)
    inertia = np.asarray(v.inertia)

    def invariants(q, w):
        momentum = np.asarray(quat_to_matrix(q)) @ (inertia * np.asarray(w))
        return momentum, 0.5 * np.sum(inertia * np.asarray(w) ** 2)

    l0, e0 = invariants(traj.quaternion[0], traj.body_rates[0])
    l1, e1 = invariants(traj.final_state.quaternion, traj.final_state.body_rates)
    assert np.max(np.abs(l1 - l0)) / np.linalg.norm(l0) < 1e-9
    assert abs(e1 - e0) / e0 < 1e-9


def test_rk4_is_fourth_order():
    _, ref = _free_spin(0.0005)
    errors = []
    steps = [0.02, 0.01, 0.005]
    for dt in steps:
        _, traj = _free_spin(dt)
        errors.append(np.linalg.norm(traj.final_state.body_rates - ref.final_state.body_rates))
    order = np.polyfit(np.log(steps), np.log(errors), 1)[0]
    assert 3.7 < order < 4.3, order
    _, coarse = _free_spin(0.01, integrator="euler")
    assert (
        np.linalg.norm(coarse.final_state.body_rates - ref.final_state.body_rates) > 10 * errors[1]
    )


def test_open_loop_rejects_bad_shapes():
    import pytest

    with pytest.raises(ValueError, match="rotor_speed_cmd"):
        hj.simulate_open_loop(V, jnp.zeros((10, 4)), 0.01)
    with pytest.raises(ValueError, match="dt"):
        hj.simulate_open_loop(V, jnp.zeros((10, 6)), 0.0)


def test_quaternion_euler_round_trip():
    from hexajax.rotation import euler_to_quat, quat_to_euler

    e = jnp.array([0.3, -0.4, 2.0])
    np.testing.assert_allclose(quat_to_euler(euler_to_quat(e)), e, atol=1e-12)
    r = np.asarray(quat_to_matrix(euler_to_quat(e)))
    # Third row of C^{B/I} = R.T (eq. 1) is the body z axis: (sφsψ + cφsθcψ, −sφcψ + cφsθsψ, cφcθ).
    f, t, p = np.asarray(e)
    zb = [
        np.sin(f) * np.sin(p) + np.cos(f) * np.sin(t) * np.cos(p),
        -np.sin(f) * np.cos(p) + np.cos(f) * np.sin(t) * np.sin(p),
        np.cos(f) * np.cos(t),
    ]
    np.testing.assert_allclose(r[:, 2], zb, atol=1e-12)
    assert jax.numpy.isfinite(quat_to_euler(euler_to_quat(jnp.array([0.0, jnp.pi / 2, 0.0])))).all()
