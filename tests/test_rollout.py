"""Rollout tests: ensembles equal single runs, no recompilation, gradients, crash handling."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import hexajax as hj
from hexajax.io import metrics_dict
from hexajax.metrics import WINDOWED, for_cost
from hexajax.rollout import _ensemble_jit, _simulate_jit

V = hj.VehicleParams.default()
TDC = hj.TDC.paper(V)
KEY = jax.random.PRNGKey(0)  # the turbulence of _scenario


def _scenario(fault_motor=1, alpha=0.6, onset=1.0, roll_deg=2.0, w20=6.0, duration=3.0):
    base = hj.Scenario.hover(
        V,
        duration=duration,
        faults=hj.Faults.make([dict(motor=fault_motor, onset=onset, alpha=alpha, rate=2.0)]),
        wind=hj.Wind(shear_w20=2.0, turbulence_w20=w20),
    )
    commands = hj.CommandSchedule(
        np.array([0.0, 0.5]),
        np.array([[10.0, 0.0, 0.0, 0.0], [10.0, math.radians(roll_deg), 0.0, 0.0]]),
    )
    return dataclasses.replace(base, commands=commands)


def test_ensemble_equals_single_runs_and_does_not_recompile():
    scenarios = [
        _scenario(m, a, o, r)
        for m, a, o, r in [(1, 0.6, 1.0, 2.0), (3, 0.0, 1.5, -1.0), (5, 0.8, 0.7, 3.0)]
    ]
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    batch = hj.stack(scenarios)
    ens = hj.simulate_ensemble(V, TDC, batch, keys)
    for i, sc in enumerate(scenarios):
        single = hj.simulate_metrics(V, TDC, sc, keys[i])
        for name in ("roll_rms_deg", "pitch_max_abs_deg", "altitude_rms_m", "recovery_time_s"):
            np.testing.assert_allclose(
                getattr(ens, name)[i], getattr(single, name), rtol=1e-9, atol=1e-12
            )
    size = _ensemble_jit._cache_size()
    other = hj.stack([_scenario(2, 0.3, 1.2, -2.0)] * 3)
    hj.simulate_ensemble(V, TDC, other, jax.random.split(jax.random.PRNGKey(9), 3))
    gains = dataclasses.replace(TDC.gains, omega_n=np.array([2.0, 2.0]))
    hj.simulate_ensemble(V, hj.TDC(gains), other, keys)
    assert _ensemble_jit._cache_size() == size


def test_batched_gains_and_bad_batch_names():
    gains = hj.stack([TDC.gains, dataclasses.replace(TDC.gains, zeta=np.array([0.5, 0.5]))])
    m = hj.simulate_ensemble(
        V, hj.TDC(gains), _scenario(), jax.random.PRNGKey(0), batched=("controller",)
    )
    assert m.roll_rms_deg.shape == (2, 3)  # members × (whole flight + 2 windows)
    assert float(m.roll_rms_deg[0, 0]) != float(m.roll_rms_deg[1, 0])
    with pytest.raises(ValueError, match="batched"):
        hj.simulate_ensemble(V, TDC, _scenario(), jax.random.PRNGKey(0), batched=("wind",))


def test_trajectory_fields_and_decimation():
    sc = _scenario()
    full = hj.simulate(V, TDC, sc, KEY)
    dec = hj.simulate(V, TDC, sc, KEY, decimation=10)
    assert full.t.shape == (300,) and dec.t.shape == (30,)
    np.testing.assert_allclose(dec.position, full.position[::10], rtol=1e-12)
    np.testing.assert_allclose(dec.t, np.arange(30) * 0.1, atol=1e-12)
    for field in (
        "velocity",
        "quaternion",
        "euler",
        "body_rates",
        "rotor_speed",
        "rotor_command",
        "wind",
        "command",
        "health",
    ):
        assert np.all(np.isfinite(getattr(dec, field)))
    np.testing.assert_allclose(
        full.final_state.position, hj.simulate(V, TDC, sc, KEY, decimation=7).final_state.position
    )


def _cost(gains, scenario, controller=TDC):
    ctrl = dataclasses.replace(controller, gains=gains)
    metrics = for_cost(hj.simulate_metrics(V, ctrl, scenario, jax.random.PRNGKey(0)))
    return jnp.sum(metrics.tracking_cost_deg2s)


def test_gradient_matches_central_differences_with_a_fault():
    sc = _scenario(w20=0.0)
    grad = jax.grad(_cost)(TDC.gains, sc)
    for field in ("omega_n", "zeta", "b_hat_inv"):
        for axis in range(2):
            base = np.asarray(getattr(TDC.gains, field), float)
            h = 1e-6 * base[axis]

            def shifted(delta, field=field, axis=axis, base=base):
                value = base.copy()
                value[axis] += delta
                return float(_cost(dataclasses.replace(TDC.gains, **{field: value}), sc))

            fd = (shifted(h) - shifted(-h)) / (2 * h)
            ad = float(getattr(grad, field)[axis])
            assert ad == pytest.approx(fd, rel=1e-4), (field, axis, ad, fd)


def test_gradients_stay_finite_with_two_dead_rotors_and_in_a_crash():
    two_dead = dataclasses.replace(
        _scenario(), faults=hj.Faults.make([dict(motor=3, onset=0.5), dict(motor=1, onset=1.0)])
    )
    g = jax.grad(_cost)(TDC.gains, two_dead)
    assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(g))

    pid = hj.PID.paper(V)
    crash = dataclasses.replace(two_dead, duration=4.0)
    metrics = hj.simulate_metrics(V, pid, crash, KEY)
    assert bool(metrics.crashed) and 0.5 < float(metrics.crash_time_s) < 4.0
    value, g = jax.value_and_grad(_cost)(pid.gains, crash, pid)
    assert np.isfinite(float(value))  # a window the crash cut off counts 0 in a cost, not NaN
    assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(g))


def test_crashed_member_freezes_and_poisons_nothing():
    crash = dataclasses.replace(
        _scenario(duration=4.0), faults=hj.Faults.make([dict(motor=3, onset=0.5)])
    )
    pid = hj.PID.paper(V)
    traj = hj.simulate(V, pid, crash, KEY)
    crashed_at = np.argmax(np.asarray(traj.crashed))
    assert crashed_at > 0
    after = np.asarray(traj.position[crashed_at:])
    np.testing.assert_array_equal(after, np.broadcast_to(after[0], after.shape))
    m = hj.simulate_ensemble(
        V,
        pid,
        hj.stack([crash, _scenario(duration=4.0)]),
        jax.random.split(jax.random.PRNGKey(0), 2),
    )
    flown = np.asarray(m.flown)
    for name in WINDOWED:  # NaN only where not flown (and the whole flight's recovery)
        value = np.asarray(getattr(m, name))
        expected = ~flown | (name == "recovery_time_s") & (np.arange(flown.shape[1]) == 0)
        np.testing.assert_array_equal(np.isnan(value), expected, err_msg=name)
    for leaf in jax.tree.leaves(dataclasses.replace(m, **{n: 0.0 for n in WINDOWED})):
        assert not np.any(np.isnan(np.asarray(leaf, float)))
    np.testing.assert_array_equal(np.asarray(m.crashed), [True, False])


def test_windows_after_a_crash_or_past_the_end_are_nan_and_null():
    """PID crashes at ~1.7 s with rotors 3 and 1 dead: the window from a fault at 2.5 s starts
    after the crash, and so does one past the 3 s flight (the crash came first)."""
    faults = hj.Faults.make(
        [dict(motor=3, onset=0.5), dict(motor=1, onset=1.0), dict(motor=5, onset=2.5, alpha=0.5)]
    )
    sc = hj.Scenario.hover(V, duration=3.0, faults=faults)
    sc = dataclasses.replace(sc, window_edges=np.append(np.asarray(sc.window_edges), 5.0))
    m = hj.simulate_metrics(V, hj.PID.paper(V), sc)
    assert bool(m.crashed) and 1.0 < float(m.crash_time_s) < 2.5
    np.testing.assert_array_equal(np.asarray(m.flown), [True, True, True, True, False, False])
    assert np.all(np.isnan(np.asarray(m.roll_rms_deg)[4:]))
    assert np.isnan(float(m.recovery_time_s[0]))  # the whole flight starts in the band
    d = metrics_dict(m)
    assert [w["status"] for w in d["windows"]] == [
        "flown",
        "flown",
        "crashed",
        "after_crash",
        "after_crash",
    ]
    assert d["overall"]["recovery_time_s"] is None
    assert d["windows"][4]["tracking_cost_deg2s"] is None
    cost = for_cost(m)
    assert np.all(np.isfinite(np.asarray(cost.tracking_cost_deg2s)))
    np.testing.assert_array_equal(np.asarray(cost.roll_rms_deg)[4:], 0.0)


def test_metrics_windows_and_recovery():
    sc = _scenario(w20=0.0)
    m = hj.simulate_metrics(V, TDC, sc)
    np.testing.assert_allclose(m.t_start, [0.0, 0.0, 1.0])
    np.testing.assert_allclose(m.t_end, [3.0, 1.0, 3.0])
    assert np.all(np.asarray(m.roll_rms_deg) <= np.asarray(m.roll_max_abs_deg) + 1e-12)
    assert not bool(m.crashed) and math.isinf(float(m.crash_time_s))
    assert 0.0 <= float(m.saturated_fraction[0]) <= 1.0


@pytest.mark.parametrize("roll_deg", [3.0, -3.0])
def test_past_the_command_is_the_overshoot_of_a_tilt_step(roll_deg):
    """roll_past_deg: the furthest the roll went past its commanded tilt, away from level, per
    window; 0 where level is commanded (pitch here) — an underdamped loop's overshoot."""
    lively = dataclasses.replace(TDC.gains, omega_n=np.array([8.0, 8.0]), zeta=np.array([0.3, 0.3]))
    traj = hj.simulate(V, hj.TDC(lively), _scenario(w20=0.0, roll_deg=roll_deg), KEY)
    t, roll = np.asarray(traj.t), np.degrees(np.asarray(traj.euler)[:, 0])
    past = np.where(np.asarray(traj.command)[:, 1] != 0.0, (roll - roll_deg) * np.sign(roll_deg), 0)
    m = traj.metrics
    for window, inside in enumerate([t < 3.0, t < 1.0, t >= 1.0]):
        assert float(m.roll_past_deg[window]) == pytest.approx(
            max(past[inside].max(), 0.0), abs=1e-9
        )
    assert 0.05 * abs(roll_deg) < float(m.roll_past_deg[1]) < abs(roll_deg)  # it overshoots
    np.testing.assert_array_equal(np.asarray(m.pitch_past_deg), 0.0)


def test_simulate_compiles_once_for_new_values():
    sc = _scenario()
    hj.simulate(V, TDC, sc, KEY)
    size = _simulate_jit._cache_size()
    hj.simulate(V, TDC, _scenario(4, 0.2, 2.0, 1.0), jax.random.PRNGKey(5))
    assert _simulate_jit._cache_size() == size


def test_a_flight_with_noise_is_never_flown_on_a_silent_default_key():
    """Turbulence or sensor noise needs its key; a calm flight on the true state needs none."""
    with pytest.raises(ValueError, match="key: this flight draws turbulence or sensor noise"):
        hj.simulate_metrics(V, TDC, _scenario())  # light turbulence
    noisy = dataclasses.replace(_scenario(w20=0.0), sensors=hj.Sensors.preset("typical"))
    with pytest.raises(ValueError, match="key:"):
        hj.simulate_metrics(V, TDC, noisy)
    calm = _scenario(w20=0.0)
    np.testing.assert_array_equal(
        hj.simulate_metrics(V, TDC, calm).roll_rms_deg,
        hj.simulate_metrics(V, TDC, calm, jax.random.PRNGKey(0)).roll_rms_deg,
    )


def test_bad_python_arguments_are_rejected_before_tracing():
    sc = _scenario()
    with pytest.raises(ValueError, match="integrator: unknown 'rk45'; allowed: rk4, euler"):
        hj.simulate(V, TDC, sc, integrator="rk45")
    with pytest.raises(ValueError, match="decimation"):
        hj.simulate(V, TDC, sc, decimation=0)


def test_stack_rejects_members_that_cannot_share_a_compile():
    with pytest.raises(ValueError, match="static fields"):
        hj.stack([_scenario(duration=3.0), _scenario(duration=4.0)])
    two_faults = dataclasses.replace(
        _scenario(), faults=hj.Faults.make([dict(motor=1, onset=1.0), dict(motor=2, onset=2.0)])
    )
    with pytest.raises(ValueError, match="different array shapes"):
        hj.stack([_scenario(), two_faults])


def test_own_loop_over_the_public_step_equals_simulate():
    """hexajax.step: init/step/finish, driven by a user's own fori_loop, is the rollout."""
    from hexajax.step import ClosedLoop

    sc = _scenario(duration=0.5)
    key = jax.random.PRNGKey(3)

    @jax.jit
    def own(vehicle, controller, scenario, key):
        loop = ClosedLoop(vehicle, controller, scenario)
        init_key, noise_key = jax.random.split(key)

        def body(k, state):
            return loop.step(state, loop.noise(noise_key, k))[0]

        return loop.finish(jax.lax.fori_loop(0, scenario.n_steps, body, loop.init(init_key)))

    mine, ref = own(V, TDC, sc, key), hj.simulate_metrics(V, TDC, sc, key)
    for a, b in zip(jax.tree.leaves(mine), jax.tree.leaves(ref)):
        np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), rtol=1e-9)


def test_scenario_refuses_a_duration_that_is_not_whole_steps():
    with pytest.raises(ValueError, match="whole number of steps"):
        hj.Scenario.hover(V, duration=1.005)
