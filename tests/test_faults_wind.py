import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import hexajax as hj
from hexajax.faults import healthy, motor_target, rotor_health
from hexajax.wind import FT, dryden_scales, dryden_step, gust_velocity, shear_speed

V = hj.VehicleParams.default()


def test_fault_profile_follows_the_documented_alpha():
    t = jnp.array([9.0, 10.0, 10.5, 12.0, 30.0])
    abrupt = hj.fault_gain(t, 10.0, 0.0, hj.ABRUPT)
    np.testing.assert_array_equal(abrupt, [1.0, 1.0, 0.0, 0.0, 0.0])
    incipient = hj.fault_gain(t, 10.0, 0.5, hj.INCIPIENT_RATE)
    expected = np.where(t > 10.0, 0.5 + 0.5 * np.exp(-0.5 * np.maximum(t - 10.0, 0)), 1.0)
    np.testing.assert_allclose(incipient, expected, rtol=1e-14)
    assert np.all(np.isfinite(jax.grad(lambda a: hj.fault_gain(10.5, 10.0, a, hj.ABRUPT))(0.3)))


def test_rotor_health_combines_entries():
    faults = hj.Faults.make(
        [
            dict(motor=2, onset=1.0, alpha=0.5),
            dict(motor=2, onset=2.0, alpha=0.5),
            dict(motor=5, onset=1.0, alpha=1.0, offset=-0.1),
            dict(motor=6, onset=1.0, alpha=1.0, reversed=True),
        ]
    )
    gain, offset, sign = (np.array(x) for x in rotor_health(faults, 3.0, 6))
    np.testing.assert_allclose(gain, [1, 0.25, 1, 1, 1, 1])
    np.testing.assert_allclose(offset, [0, 0, 0, 0, -0.1, 0])
    np.testing.assert_array_equal(sign, [1, 1, 1, 1, 1, -1])
    cmd = (500.0,) * 6
    target = np.array(motor_target(rotor_health(faults, 3.0, 6), cmd, 0.0, 937.0))
    assert target[1] == pytest.approx(250.0)
    assert target[4] == pytest.approx(math.sqrt(500.0**2 - 0.1 * 937.0**2))
    assert target[5] == pytest.approx(-500.0)


def test_one_speed_rule_commands_clip_to_the_esc_range_faults_act_after():
    # A negative or too-large command is clipped to [Ω_min, Ω_max]; it is never a reversal.
    cmd = (-300.0, 50.0, 2000.0, 500.0, 500.0, 500.0)
    target = np.array(motor_target(healthy(6), cmd, 100.0, 937.0))
    np.testing.assert_allclose(target, [100.0, 100.0, 937.0, 500.0, 500.0, 500.0])
    # A fault acts on the clipped drive: a dead rotor stops below Ω_min, F4 still reverses.
    faults = hj.Faults.make(
        [dict(motor=1, onset=0.0), dict(motor=2, onset=0.0, alpha=1.0, reversed=True)]
    )
    target = np.array(motor_target(rotor_health(faults, 1.0, 6), cmd, 100.0, 937.0))
    assert target[0] == 0.0 and target[1] == pytest.approx(-100.0)
    # simulate_open_loop uses the same rule.
    v = V.replace(rotor_speed_min=100.0)
    traj = hj.simulate_open_loop(v, jnp.full((200, 6), -500.0), 0.01)
    np.testing.assert_allclose(
        traj.final_state.rotor_speed,
        100.0 + (v.hover_rotor_speed() - 100.0) * np.exp(-20.0 * 2.0),
        rtol=1e-3,
    )


def test_f1_rotor_produces_no_thrust_after_onset():
    scenario = hj.Scenario.hover(V, duration=1.5, faults=hj.Faults.make([dict(motor=3, onset=0.5)]))
    traj = hj.simulate(V, hj.TDC.paper(V), scenario)
    t = np.asarray(traj.t)
    thrust = V.thrust_coeff * np.asarray(traj.rotor_speed[:, 2]) ** 2
    hover = V.mass * V.gravity / 6
    after = t > 0.5
    assert np.all(np.diff(thrust[after]) <= 1e-12)  # spinning down from the onset on
    assert np.all(thrust[t > 0.85] < 1e-6 * hover)  # motor lag: 7 time constants later
    np.testing.assert_array_equal(np.asarray(traj.health[after, 2]), 0.0)


def test_paper_fault_preset():
    f = hj.Faults.paper()
    np.testing.assert_array_equal(f.motor, [2, 0, 3])
    np.testing.assert_array_equal(f.onset, [10.0, 20.0, 30.0])
    np.testing.assert_array_equal(f.alpha, [0.0, 0.0, 0.5])
    assert math.isinf(f.rate[0]) and f.rate[2] == hj.INCIPIENT_RATE


def test_shear_and_gust():
    w = hj.Wind(
        shear_w20=5.0, gust_amplitude=np.array([2.0, 0.0, 0.0]), gust_onset=1.0, gust_duration=2.0
    )
    assert float(shear_speed(w, 20 * FT)) == pytest.approx(5.0)
    assert float(shear_speed(w, 0.1)) == pytest.approx(float(shear_speed(w, 3 * FT)))
    assert float(shear_speed(w, 10.0)) > 5.0
    g = [float(gust_velocity(w, t)[0]) for t in (0.5, 2.0, 3.0, 10.0)]
    np.testing.assert_allclose(g, [0.0, 1.0, 2.0, 2.0], atol=1e-12)


def test_dryden_scales_at_100_ft():
    (su, sv, sw), (lu, lv, lw) = dryden_scales(hj.Wind(turbulence_w20=10.0), 100 * FT)
    assert float(lu) / FT == pytest.approx(505.169, abs=1e-3)
    assert float(su / sw) == pytest.approx(1.7158, abs=1e-4)
    assert float(lw) / FT == pytest.approx(100.0)


def _dryden_samples(wind, altitude, airspeed, dt, n_steps, n_chains, key):
    from hexajax.wind import stationary_dryden_state

    def chain(k):
        k0, k1 = jax.random.split(k)
        state = stationary_dryden_state(jax.random.normal(k0, (5,)))
        noise = jax.random.normal(k1, (n_steps, 5))

        def step(s, e):
            s, turb = dryden_step(s, tuple(e), wind, altitude, airspeed, dt)
            return s, jnp.stack(turb)

        return jax.lax.scan(step, state, noise)[1]

    return jax.vmap(chain)(jax.random.split(key, n_chains))  # (chains, steps, 3)


def test_dryden_variance_and_correlation_length():
    wind = hj.Wind(turbulence_w20=hj.TURBULENCE_W20["moderate"])
    h, airspeed, dt = 30.0, 10.0, 0.05
    (su, sv, sw), (lu, lv, lw) = (np.array(x, float) for x in dryden_scales(wind, h))
    x = np.asarray(_dryden_samples(wind, h, airspeed, dt, 4000, 256, jax.random.PRNGKey(1)))
    sigma = x.std(axis=(0, 1))
    # 256 chains of ~ (4000 dt) / (L/V) correlation times each: a few % statistical error.
    np.testing.assert_allclose(sigma, [su, sv, sw], rtol=0.06)

    def corr(series, lag):
        a, b = series[:, :-lag], series[:, lag:]
        return np.mean(a * b) / np.mean(series**2)

    lag_u = int(round(lu / airspeed / dt))  # one correlation length: R_u = e^-1
    assert corr(x[..., 0], lag_u) == pytest.approx(math.exp(-1), abs=0.06)
    lag_w = int(round(lw / airspeed / dt))  # R_w(ξ = 1) = (1 − ½) e^-1
    assert corr(x[..., 2], lag_w) == pytest.approx(0.5 * math.exp(-1), abs=0.05)


def test_turbulence_is_deterministic_per_key():
    sc = hj.Scenario.hover(V, duration=1.0, wind=hj.Wind(turbulence_w20=8.0))
    ctrl = hj.TDC.paper(V)
    a = hj.simulate(V, ctrl, sc, jax.random.PRNGKey(3))
    b = hj.simulate(V, ctrl, sc, jax.random.PRNGKey(3))
    c = hj.simulate(V, ctrl, sc, jax.random.PRNGKey(4))
    np.testing.assert_array_equal(a.wind, b.wind)  # one compiled function, one key: exact
    assert np.max(np.abs(np.asarray(a.wind) - np.asarray(c.wind))) > 0.1
