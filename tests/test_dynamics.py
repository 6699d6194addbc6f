import jax
import jax.numpy as jnp
import numpy as np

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


def test_gyroscopic_term_follows_eq3():
    # Ω_G > 0 (only CCW-signed rotors spinning) and q > 0: ṗ = −J_r q Ω_G / I_x.
    v = V.without_drag()
    spin = jnp.array([500.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    s = hj.initial_state(v, body_rates=(0.0, 1.0, 0.0), rotor_speed=spin)
    expected = -v.rotor_inertia * 1.0 * 500.0 / v.inertia[0]
    assert float(_derivative(s, spin, v).body_rates[0]) == np.float64(expected)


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
