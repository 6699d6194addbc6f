"""Sensors, estimator and latency (hexajax/sensors.py): noise statistics against their stated
densities, ``ideal`` against a flight without a sensor model (to round-off, one compile for
every preset), estimator convergence and accuracy, exact latency shifts, and noisy gradients
against finite differences. Float64 (conftest).

Flights share compiled functions: every closed-loop flight here has the structure of the
paper's 12 s scenario (three fault entries, three command entries) or of one 20 s hover.
"""

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from roundoff import assert_same_to_roundoff  # tests/ is on sys.path (pytest rootdir)

import hexajax as hj
from hexajax import sensors as S
from hexajax import vec
from hexajax.control.measurement import measure
from hexajax.dynamics import initial_state, to_body
from hexajax.faults import Faults
from hexajax.rollout import _simulate_jit
from hexajax.scenario import CommandSchedule
from hexajax.step import ClosedLoop

V = hj.VehicleParams.default()
DT = 0.01


def _paper(duration=12.0):
    return hj.Scenario.paper(V, duration=duration)


def _hover_like_paper(fault_at=2.0, duration=12.0):
    """Steady hover at 10 m in calm air with one F1 (rotor 1) at ``fault_at``, built with the
    paper scenario's shapes so that it reuses the compiled flight."""
    sc = _paper(duration)
    faults = Faults.make([dict(motor=1, onset=fault_at)] + [dict(motor=1, onset=math.inf)] * 2)
    commands = CommandSchedule(np.zeros(3), np.tile([10.0, 0.0, 0.0, 0.0], (3, 1)))
    return dataclasses.replace(
        sc,
        faults=faults,
        commands=commands,
        wind=hj.Wind.calm(),
        initial=initial_state(V, position=(0.0, 0.0, 10.0)),
    )


def _tdc(inertia_fraction):
    """The paper's TDC with B̂⁻¹ = fraction × the inertia (B·B̂⁻¹ = fraction)."""
    gains = hj.TDCGains.paper(V)
    return hj.TDC(
        dataclasses.replace(gains, b_hat_inv=np.asarray(V.inertia)[:2] * inertia_fraction)
    )


def _fly(scenario, sensors, controller=None):
    flown = dataclasses.replace(scenario, sensors=sensors)
    return hj.simulate(V, controller or hj.TDC.paper(V), flown, jax.random.PRNGKey(0))


# The command-form TDC is stable for B·B̂⁻¹ < 0.35 with typical latency, < 0.25 with two
# steps of it (README, experiments/stability_map.py): these fly the latency and estimator tests.
LATENCY_TDC = _tdc(0.1)
STABLE_TDC = _tdc(0.25)


# --- noise statistics ------------------------------------------------------------------------


@functools.partial(jax.jit, static_argnames="n_steps")
def _static_readings(s: S.Sensors, key, n_steps=4000):
    """Gyro error and true gyro bias of a hovering vehicle held still, at every step, with the
    noise drawn as the closed loop draws it (ClosedLoop.block)."""
    sc = dataclasses.replace(hj.Scenario.hover(V, duration=40.0, dt=DT), sensors=s)
    loop = ClosedLoop(V, hj.TDC.paper(V), sc)
    coeffs = S.prepare(s, DT)
    state0, body = S.init_state(
        s, coeffs, to_body(sc.initial), jax.random.fold_in(key, 1), V.gravity
    )
    truth = measure(body)

    def step(state, k):
        _, noise = loop.noise(key, k)
        state, read, _ = S.sense(
            s, coeffs, state, body, truth, noise, DT, V.gravity, V.hover_rotor_speed()
        )
        return state, (read.body_rates[0] - truth.body_rates[0], state.gyro_bias[0])

    _, (error, bias) = jax.lax.scan(step, state0, jnp.arange(n_steps))
    return error, bias


QUIET = dict(attitude_kp=0.0, attitude_ki=0.0)  # the estimator leaves the gyro reading alone


@pytest.mark.parametrize("density", [3.394e-4, 1e-3])
def test_gyro_white_noise_has_the_stated_density(density):
    error, _ = _static_readings(S.Sensors(gyro_noise=density, **QUIET), jax.random.PRNGKey(1))
    sigma = density * math.sqrt(1.0 / DT)  # per sample at the control rate
    # 4,000 samples: the sample std is within 1/√(2·4000) ≈ 1.1 % of σ (1 s.d.); allow 5 s.d.
    assert abs(float(np.std(error)) / sigma - 1.0) < 0.056
    assert abs(float(np.mean(error))) < 5 * sigma / math.sqrt(4000)


def test_vibration_scales_with_rotor_speed_squared():
    hover = V.hover_rotor_speed()
    assert float(S.vibration_scale((hover,) * 6, hover)) == pytest.approx(1.0)
    assert float(S.vibration_scale((2 * hover,) * 6, hover)) == pytest.approx(4.0)
    error, _ = _static_readings(S.Sensors(gyro_vibration=0.02, **QUIET), jax.random.PRNGKey(2))
    assert abs(float(np.std(error)) / 0.02 - 1.0) < 0.056


def test_gyro_bias_random_walk_variance_grows_linearly():
    walk = 1e-3
    s = S.Sensors(gyro_walk=walk, **QUIET)
    keys = jax.random.split(jax.random.PRNGKey(3), 500)
    _, bias = jax.vmap(lambda k: _static_readings(s, k, n_steps=1600))(keys)
    bias = np.asarray(bias)
    for steps in (100, 400, 1600):  # t = 1, 4, 16 s
        var = float(np.var(bias[:, steps - 1]))
        # relative s.d. of a variance estimate of 500 draws: √(2/500) ≈ 6.3 %; allow 4 s.d.
        assert abs(var / (walk**2 * steps * DT) - 1.0) < 0.25, steps


def test_same_key_same_noise_and_presets_differ_only_in_values():
    a = _static_readings(S.Sensors.preset("typical"), jax.random.PRNGKey(4))
    b = _static_readings(S.Sensors.preset("typical"), jax.random.PRNGKey(4))
    # The same compiled function on the same key: deterministic on any CPU, so exact.
    np.testing.assert_array_equal(np.asarray(a[0]), np.asarray(b[0]))
    assert jax.tree.structure(S.Sensors.preset("typical")) == jax.tree.structure(
        S.Sensors.preset("harsh")
    )


# --- ideal sensing and compile sharing -----------------------------------------------------


def test_ideal_preset_equals_a_flight_without_sensors_and_presets_share_a_compile():
    sc = _paper()
    without = _fly(sc, None)
    before = _simulate_jit._cache_size()
    ideal = _fly(sc, S.Sensors.preset("ideal"))
    # Two programs (with and without the sensor model): equal to round-off (tests/roundoff.py).
    for (path, a), b in zip(jax.tree_util.tree_leaves_with_path(without), jax.tree.leaves(ideal)):
        assert_same_to_roundoff(np.asarray(b), np.asarray(a), err_msg=str(path))
    flights = {name: _fly(sc, S.Sensors.preset(name)) for name in ("typical", "harsh")}
    assert _simulate_jit._cache_size() == before + 1  # ideal, typical and harsh: one compile
    for name, traj in flights.items():
        m = traj.metrics
        assert float(m.estimate_error_deg[0]) > 0.05, name  # the estimate is not the truth
        assert float(m.motor_activity[0]) > float(without.metrics.motor_activity[0]), name


def test_unknown_preset_and_filter_are_refused():
    with pytest.raises(ValueError, match="sensors: unknown preset 'bogus'; allowed: ideal"):
        S.Sensors.preset("bogus")
    with pytest.raises(ValueError, match="gyro_filter"):
        S.Sensors(gyro_filter="notch")


# --- latency -------------------------------------------------------------------------------


def _first_deviation(x, start=150, tol=1e-9):
    """First step after ``start`` (steady hover by then) at which ``x`` leaves its value there."""
    x = np.asarray(x)
    moved = np.any(np.abs(x[start:] - x[start]) > tol, axis=-1)
    assert moved.any()
    return start + int(np.argmax(moved))


@pytest.mark.parametrize("k", [1, 2])
def test_measurement_latency_delays_the_response_by_exactly_k_steps(k):
    sc = _hover_like_paper()
    base = _fly(sc, S.Sensors(truth=1.0), LATENCY_TDC)
    late = _fly(sc, S.Sensors(truth=1.0, measurement_delay=float(k)), LATENCY_TDC)
    # The controller first reacts to the fault at 2 s (step 200) k steps later.
    first = _first_deviation(base.rotor_command)
    assert 200 < first <= 203
    assert _first_deviation(late.rotor_command) == first + k
    # The delayed reading is a copy out of the delay buffer: exact.
    np.testing.assert_array_equal(
        np.asarray(late.euler_read[first + k : first + k + 20]),
        np.asarray(late.euler[first : first + 20]),
    )


@pytest.mark.parametrize("m", [1, 2])
def test_actuator_latency_delays_the_healthy_rotors_by_exactly_m_steps(m):
    sc = _hover_like_paper()
    base = _fly(sc, S.Sensors(truth=1.0), LATENCY_TDC)
    late = _fly(sc, S.Sensors(truth=1.0, actuator_delay=float(m)), LATENCY_TDC)
    healthy = np.asarray(base.rotor_speed)[:, 1:]  # rotor 1 is the failed one
    first = _first_deviation(healthy)
    assert _first_deviation(np.asarray(late.rotor_speed)[:, 1:]) == first + m
    # The controller's own commands start at the same step; only the motors get them late.
    assert _first_deviation(late.rotor_command) == _first_deviation(base.rotor_command)


# --- estimator -----------------------------------------------------------------------------

HOVER_20 = dataclasses.replace(
    hj.Scenario.hover(V, duration=20.0), commands=CommandSchedule.step_manoeuvre(20.0)
)


@jax.jit
def _fly_with_estimate_error(sensors, roll_error_deg, key):
    """The 20 s step manoeuvre with the estimate started ``roll_error_deg`` off the truth;
    returns (t, max(|roll|, |pitch|) estimate error [deg] read by the controller, crashed, the
    tilt [deg] the accelerometer's turn-on bias alone puts on a level estimate)."""
    sc = dataclasses.replace(HOVER_20, sensors=sensors)
    loop = ClosedLoop(V, STABLE_TDC, sc, record=True)
    key_init, key_noise = jax.random.split(key)
    state = loop.init(key_init)
    half = jnp.radians(roll_error_deg) / 2.0  # the aligned estimate ⊗ a roll error
    q0 = state.sensing.quaternion
    turn = vec.quat_derivative(q0, (1.0, 0.0, 0.0))  # ½ q0 ⊗ (0, x̂)
    q = vec.add(vec.scale(jnp.cos(half), q0), vec.scale(2.0 * jnp.sin(half), turn))
    state = dataclasses.replace(state, sensing=dataclasses.replace(state.sensing, quaternion=q))
    state, rows = jax.lax.scan(
        lambda c, k: loop.step(c, loop.noise(key_noise, k)), state, jnp.arange(sc.n_steps)
    )
    error = jnp.max(jnp.abs(rows["euler_read"][:, :2] - rows["euler"][:, :2]), axis=1)
    bx, by, _ = state.sensing.accel_bias
    bias_tilt = jnp.degrees(jnp.arctan(jnp.maximum(jnp.abs(bx), jnp.abs(by)) / V.gravity))
    return rows["t"], jnp.degrees(error), loop.finish(state).crashed, bias_tilt


def test_estimator_converges_from_a_10_degree_error():
    t, error, crashed, bias_tilt = _fly_with_estimate_error(
        S.Sensors.preset("typical"), 10.0, jax.random.PRNGKey(5)
    )
    t, error = np.asarray(t), np.asarray(error)
    assert not bool(crashed)
    # 10° on top of the aligned estimate's bias tilt; read one step late (typical)
    assert error[:5].max() == pytest.approx(10.0, abs=float(bias_tilt) + 0.3)
    # k_p = 0.2 rad/s: a 5 s time constant; within 1.5° after 6 s (measured ≤ 1.0°), and the
    # integral term's wind-up from the initial error (k_i = 0.01 1/s) keeps it under 4° after.
    assert error[(t >= 6.0) & (t < 10.0)].max() < 1.5
    assert error[t >= 10.0].max() < 4.0


def test_estimate_stays_within_a_degree_of_its_bias_tilt_with_typical_sensors():
    for seed in (6, 7, 8):
        t, error, crashed, bias_tilt = _fly_with_estimate_error(
            S.Sensors.preset("typical"), 0.0, jax.random.PRNGKey(seed)
        )
        assert not bool(crashed)
        # The accelerometer's turn-on bias tilts the estimate by b/g (σ = 0.196 m/s²: 1.1°),
        # which no estimator without another reference removes; noise, the manoeuvre's
        # accelerations and the measurement delay add less than a degree to it.
        assert float(np.max(error)) < float(bias_tilt) + 1.0, (seed, float(bias_tilt))


def test_ground_alignment_starts_the_estimate_at_the_accelerometer_bias_tilt():
    # An autopilot aligns on the ground with its (biased) accelerometer, so the tilt error
    # b_a / g is there from the first step and stays: the estimator starts at its fixed point.
    # (Started at the true attitude, the error would grow over 1/k_p = 5 s, and a tune could
    # buy a 6 s flight's accuracy with an estimator too slow to ever learn the tilt.)
    quiet = S.Sensors(truth=0.0, accel_bias=0.3, attitude_kp=0.2, attitude_ki=0.01)
    sc = dataclasses.replace(hj.Scenario.hover(V, duration=8.0, dt=DT), sensors=quiet)
    for seed in (1, 2):
        key = jax.random.PRNGKey(seed)
        flight = hj.simulate(V, STABLE_TDC, sc, key)
        key_init, _ = jax.random.split(key)  # as the rollout draws the turn-on biases
        bx, by, bz = ClosedLoop(V, STABLE_TDC, sc).init(key_init).sensing.accel_bias
        tilt = np.degrees(np.arctan2([by, -bx], V.gravity + bz))  # roll: b_y, pitch: −b_x
        error = np.degrees(np.asarray(flight.euler_read - flight.euler)[:, :2])
        assert np.max(np.abs(tilt)) > 0.3, (seed, tilt)  # a bias worth measuring
        np.testing.assert_allclose(error[0], tilt, atol=0.05 * np.max(np.abs(tilt)))
        # It stays there: the tilted hover's drift, seen by the GNSS aiding's 2 rad/s lag,
        # moves it by about 0.1° over 8 s (measured 0.11° of 2.07°, 0.09° of 0.92°).
        assert np.ptp(error, axis=0).max() < 0.15 * np.max(np.abs(tilt)), seed
        # The body starts trimmed for its estimate (the estimate reads level, the truth is at
        # −tilt, as in a steady hover after take-off), an error no gain can see; the metrics
        # judge attitude against it (metrics.accumulate), so they see no start-up transient.
        np.testing.assert_allclose(
            np.degrees(np.asarray(flight.euler)[:5, :2]).mean(axis=0),
            -tilt,
            atol=0.05 * np.max(np.abs(tilt)),
        )
        settled = np.degrees(np.asarray(flight.euler)[-100:, :2])
        np.testing.assert_allclose(settled.mean(axis=0), -tilt, atol=0.1 * np.max(np.abs(tilt)))
        m = flight.metrics
        judged = np.array([float(m.roll_rms_deg[0]), float(m.pitch_rms_deg[0])])
        true_rms = np.sqrt(np.mean(np.degrees(np.asarray(flight.euler)[:, :2]) ** 2, axis=0))
        assert np.all(true_rms > 0.9 * np.abs(tilt)), (seed, true_rms, tilt)
        assert np.all(judged < 0.1 * np.max(np.abs(tilt))), (seed, judged, tilt)


# --- stability with latency and the gyro filter --------------------------------------------


def test_latency_and_gyro_filter_shrink_the_command_form_stable_range():
    from hexajax.control.stability import scalar_loop_growth

    typical = dict(measurement_delay=1, actuator_delay=1, gyro_cutoff_hz=30.0)
    assert scalar_loop_growth(0.25, **typical) < 1.0
    assert scalar_loop_growth(0.5, **typical) > 1.0  # edge 0.35 (experiments/stability_map.py)
    assert scalar_loop_growth(2.0, "actuator_model", **typical) < 1.0  # INDI form: edge 2.5


# --- gradients with noise ------------------------------------------------------------------


def test_noisy_gradient_matches_central_differences():
    from tuning.ensemble import Flight, SplitSpec, build
    from tuning.objective import Objective
    from tuning.params import GainSpace

    spec = SplitSpec(faults=("F1:2",), onsets=(0.5,), turbulence=(2.5,), sensors=("typical",))
    ens = build(spec, Flight(duration=1.5), V, seed=0, split="train")
    space = GainSpace.for_vehicle(V, ("omega_n", "b_hat_inv"))
    start = dataclasses.replace(hj.TDCGains.paper(V), b_hat_inv=np.asarray(V.inertia)[:2] * 0.3)
    objective = Objective(space, hj.TDC(start), V, ens)
    z = space.from_gains(start)
    value, grad = objective.value_and_grad(z, mode="forward")  # compiles in half the time
    assert np.isfinite(float(value)) and value > 0
    flat = np.asarray(space.flatten(z), dtype=float)
    slope = np.asarray(space.flatten(grad), dtype=float)
    assert np.all(np.isfinite(slope)) and np.any(np.abs(slope) > 0)
    h = 1e-5
    for i in range(flat.size):  # common random numbers: the same keys in every evaluation
        e = np.zeros_like(flat)
        e[i] = h
        fd = (
            float(objective.evaluate(space.unflatten(flat + e))[0])
            - float(objective.evaluate(space.unflatten(flat - e))[0])
        ) / (2 * h)
        assert fd == pytest.approx(slope[i], rel=1e-4, abs=1e-7), i


# --- the application layer -----------------------------------------------------------------


def test_simulate_with_typical_sensors_records_the_model_and_its_metrics(tmp_path, capsys):
    import json

    import pandas as pd

    from hexajax.cli import main

    out = tmp_path / "sim"
    assert main(["simulate", "--duration", "12", "--sensors", "typical", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["sensors"]["preset"] == "typical"
    assert metrics["sensors"]["measurement_delay"] == 1.0
    overall = metrics["overall"]
    assert overall["estimate_error_deg"] > 0.05 and overall["motor_activity"] > 0
    # The paper's gains (B·B̂⁻¹ = 1) are outside the command form's stable range with one step
    # of measurement and of ESC latency (edge 0.35): the flight diverges (docs/physics.md §8).
    assert metrics["crashed"] is True
    frame = pd.read_csv(out / "trajectory.csv")
    assert {"roll_read_deg", "pitch_read_deg"} <= set(frame)
    assert not np.allclose(frame["pitch_read_deg"], frame["pitch_deg"])


def test_cli_preset_names_are_the_library_presets():
    from hexajax.cli import SENSOR_PRESETS

    assert SENSOR_PRESETS == S.PRESET_NAMES


def test_ideal_member_has_finite_gradients_and_an_off_filter_has_a_finite_state():
    """σ = 0 and a switched-off gyro filter are ordinary values of the traced model: no NaN in
    the carry or the derivative (an ideal member may share an ensemble with noisy ones)."""
    ideal = S.Sensors.preset("ideal")
    for dt in (0.004, 0.005, 0.01):
        k = S.prepare(ideal, dt)
        assert np.all(np.isfinite(np.asarray(S._filter_at_rest(k, jnp.float32(0.3)), float)))
    body = to_body(initial_state(V, position=(0.0, 0.0, 10.0)))
    truth = measure(body)

    def read_rate(vibration):
        s = dataclasses.replace(ideal, truth=0.0, gyro_vibration=vibration)
        k = S.prepare(s, DT)
        state, _ = S.init_state(s, k, body, jax.random.PRNGKey(0), V.gravity)  # no accel bias
        _, read, _ = S.sense(
            s, k, state, body, truth, (jnp.ones(()),) * 11, DT, V.gravity, V.hover_rotor_speed()
        )
        return read.body_rates[0]

    assert np.isfinite(float(jax.grad(read_rate)(0.0)))


def test_latency_warning_names_the_edge_the_gains_cross():
    from hexajax.control import make
    from hexajax.control.stability import LATENCY_EDGES, latency_warning

    v = hj.VehicleParams.default()
    typical, harsh = hj.Sensors.preset("typical"), hj.Sensors.preset("harsh")
    paper = make("tdc", vehicle=v)
    assert latency_warning(paper, v, None) is None  # ratio 1 < 1.95 without latency
    assert "stable edge 0.35" in latency_warning(paper, v, typical)
    scaled = dataclasses.replace(paper.gains, b_hat_inv=np.asarray(v.inertia[:2]) * 0.2)
    assert latency_warning(dataclasses.replace(paper, gains=scaled), v, typical) is None
    assert latency_warning(dataclasses.replace(paper, gains=scaled), v, harsh) is None
    robust = dataclasses.replace(paper.gains, b_hat_inv=np.asarray(v.inertia[:2]) * 0.30)
    assert latency_warning(dataclasses.replace(paper, gains=robust), v, harsh) is None  # flies
    assert latency_warning(make("indi", vehicle=v), v, harsh) is None  # edge 2.0
    assert latency_warning(make("pid", vehicle=v), v, harsh) is None
    assert LATENCY_EDGES[("command", False)][(1, 1)] == 0.35  # docs/physics.md §8's table
