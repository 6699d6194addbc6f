"""The px4 controller kind against hand-computed PX4 outputs (attitude P, rate PID, integrator
rules, filters, allocation and its normalisation), the Typhoon H480 preset in closed loop,
parameter files both ways and ``hexajax export``."""

import dataclasses
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hexajax import Scenario, filters, simulate, simulate_metrics
from hexajax.errors import ConfigError
from hexajax.faults import Faults
from hexajax.metrics import CRASH_REASONS
from hexajax.px4 import PX4, Airframe, PX4Gains, allocation, params
from hexajax.px4.attitude import integrate, rate_setpoint, rate_torque
from hexajax.px4.linear import roll_step
from hexajax.px4.typhoon import AIRFRAME_PARAMS, px4_controller, rigid_body, typhoon_h480
from hexajax.rotation import euler_to_quat
from hexajax.scenario import CommandSchedule

ROOT = Path(__file__).resolve().parents[1]
P3 = jnp.array([6.5, 6.5, 2.8])
RATE_MAX = jnp.radians(jnp.array([220.0, 220.0, 200.0]))


def _q(roll=0.0, pitch=0.0, yaw=0.0):
    return tuple(euler_to_quat(jnp.array([roll, pitch, yaw])))


# --- attitude P law ------------------------------------------------------------------------


def test_attitude_law_pure_roll_error_is_p_times_twice_the_half_angle_sine():
    rate = rate_setpoint(_q(), _q(roll=0.1), P3, 0.4, RATE_MAX)
    np.testing.assert_allclose(rate, [6.5 * 2 * math.sin(0.05), 0.0, 0.0], atol=1e-12)


def test_attitude_law_yaw_weight_scales_the_yaw_angle_and_mc_yaw_p_compensates():
    # Pure yaw error ψ: the weighted set point turns by w ψ, and MC_YAW_P / w acts on it.
    psi, w = 0.3, 0.4
    rate = rate_setpoint(_q(), _q(yaw=psi), P3, w, RATE_MAX)
    np.testing.assert_allclose(rate, [0.0, 0.0, 2.8 / w * 2 * math.sin(w * psi / 2)], atol=1e-12)
    # yaw weight 0: no rescaling of MC_YAW_P and no yaw action
    rate = rate_setpoint(_q(), _q(yaw=psi), P3, 0.0, RATE_MAX)
    np.testing.assert_allclose(rate, 0.0, atol=1e-12)


def test_attitude_law_limits_each_axis_to_its_max_rate():
    roll = rate_setpoint(_q(), _q(roll=1.2), P3, 0.4, RATE_MAX)
    pitch = rate_setpoint(_q(), _q(pitch=-1.0), P3, 0.4, RATE_MAX)
    np.testing.assert_allclose(
        [roll[0], pitch[1]], [math.radians(220.0), -math.radians(220.0)], rtol=1e-12
    )


def test_attitude_law_opposite_thrust_axes_turn_about_a_perpendicular_axis():
    # Set point upside down (roll π): PX4's half turn about an axis perpendicular to z; finite.
    rate = rate_setpoint(_q(), _q(roll=math.pi), P3, 0.4, RATE_MAX)
    assert np.all(np.isfinite(rate)) and float(jnp.hypot(rate[0], rate[1])) > 1.0
    grad = jax.grad(lambda r: rate_setpoint(_q(), _q(roll=r), P3, 0.4, RATE_MAX)[0])(math.pi)
    assert np.isfinite(float(grad))


def test_attitude_law_tilt_is_served_before_yaw():
    # Tilt and yaw error together with yaw weight 0: the reduced attitude alone, the shortest
    # rotation of the thrust axis (tilt 0.2 rad here), with no yaw component.
    rate = rate_setpoint(_q(), _q(roll=0.2, yaw=0.5), P3, 0.0, RATE_MAX)
    assert abs(float(rate[2])) < 1e-12
    assert float(jnp.hypot(rate[0], rate[1])) == pytest.approx(6.5 * 2 * math.sin(0.1))


# --- rate law and integrator ---------------------------------------------------------------


def test_rate_law_p_i_d_ff_by_hand():
    # K = 2 scales P, I, D (PX4's ideal form); FF does not.
    k, p, i, d, ff = 2.0, 0.15, 0.2, 0.003, 0.05
    sp, rate, accel, integ = (
        jnp.array([1.0, 0, 0]),
        jnp.array([0.4, 0, 0]),
        jnp.array([3.0, 0, 0]),
        jnp.array([0.02, 0, 0]),
    )  # noqa: E501
    torque = rate_torque(sp, rate, accel, integ, k * p, k * d, ff)
    assert float(torque[0]) == pytest.approx(2 * 0.15 * 0.6 + 0.02 - 2 * 0.003 * 3.0 + 0.05 * 1.0)
    new = integrate(integ, sp - rate, k * i, 0.3, jnp.zeros(3), 0.01)
    fade = 1 - (0.6 / math.radians(400)) ** 2
    assert float(new[0]) == pytest.approx(0.02 + fade * 2 * 0.2 * 0.6 * 0.01)


def test_integrator_fades_out_at_400_deg_s_is_clamped_and_stops_toward_saturation():
    e = jnp.radians(jnp.array([200.0, 400.0, 500.0]))
    new = integrate(jnp.zeros(3), e, 1.0, 10.0, jnp.zeros(3), 0.01)
    np.testing.assert_allclose(new, [0.75 * float(e[0]) * 0.01, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(
        integrate(jnp.full(3, 0.29), jnp.full(3, 1.0), 1.0, 0.3, jnp.zeros(3), 1.0), 0.3
    )
    # saturated positive: a positive error does not grow it, a negative one still shrinks it
    sat = jnp.array([1.0, 1.0, -1.0])
    new = integrate(jnp.full(3, 0.1), jnp.array([0.5, -0.5, -0.5]), 1.0, 0.3, sat, 0.01)
    assert float(new[0]) == pytest.approx(0.1)
    assert float(new[1]) < 0.1 and float(new[2]) == pytest.approx(0.1)


# --- filters -------------------------------------------------------------------------------


@pytest.mark.parametrize("cutoff, rate", [(30.0, 400.0), (30.0, 100.0), (80.0, 1000.0)])
def test_butterworth_has_unit_dc_gain_and_minus_3_db_at_its_cutoff(cutoff, rate):
    b0, b1, b2, a1, a2 = (float(c) for c in filters.butterworth(cutoff, 1.0 / rate))
    z = np.exp(1j * 2 * np.pi * np.array([0.0, cutoff]) / rate)
    h = (b0 + b1 / z + b2 / z**2) / (1 + a1 / z + a2 / z**2)
    np.testing.assert_allclose(np.abs(h), [1.0, 1 / math.sqrt(2)], rtol=1e-9)


# --- allocation ----------------------------------------------------------------------------


def _typhoon_alloc():
    frame = px4_controller().airframe
    e = frame.effectiveness()
    scale = allocation.scales(e)
    return e, scale, allocation.mix(e, scale)


def test_px4_normalisation_by_hand_for_the_typhoon_hexa_x():
    _, _, m = _typhoon_alloc()
    m = np.asarray(m)
    # roll/pitch: the larger column has squared norm n/2; yaw: its largest entry is 1
    assert max(np.sum(m[:, 0] ** 2), np.sum(m[:, 1] ** 2)) == pytest.approx(3.0)
    assert np.max(m[:, 2]) == pytest.approx(1.0)
    # thrust: a collective of 1 asks every rotor for output 1 (thrust-z is −collective)
    np.testing.assert_allclose(-m[:, 3], 1.0, rtol=1e-9)
    # By hand: the roll column of the pseudo-inverse is −PY / Σ PY² = −PY / 3, of norm² 1/3; the
    # pitch column PX / 3 likewise; the scale √((1/3) / 3) = 1/3 leaves exactly −PY and PX.
    frame = px4_controller().airframe
    np.testing.assert_allclose(m[:, 0], -np.asarray(frame.py), atol=1e-6)
    np.testing.assert_allclose(m[:, 1], np.asarray(frame.px), atol=1e-6)


def test_allocation_realises_a_feasible_demand_and_reports_nothing_unallocated():
    e, scale, m = _typhoon_alloc()
    r = allocation.allocate(m, e, scale, jnp.array([0.05, -0.03, 0.02]), -0.45)
    assert not bool(r.saturated)
    np.testing.assert_allclose(r.unallocated, 0.0, atol=1e-9)
    np.testing.assert_allclose((e @ r.outputs) * scale, [0.05, -0.03, 0.02, -0.45], atol=1e-9)


def test_desaturation_keeps_roll_before_yaw_and_reports_what_it_missed():
    e, scale, m = _typhoon_alloc()
    # At hover, a roll demand the rotors can just carry plus a yaw demand they cannot: yaw goes.
    r = allocation.allocate(m, e, scale, jnp.array([0.4, 0.0, 0.8]), -0.45)
    out = np.asarray(r.outputs)
    assert np.all((out >= 0) & (out <= 1))
    realised = np.asarray((e @ r.outputs) * scale)
    assert realised[0] == pytest.approx(0.4, rel=1e-6)
    assert 0 <= realised[2] < 0.8
    np.testing.assert_array_equal(allocation.saturation_signs(r.unallocated), [0.0, 0.0, 1.0])


def test_reducing_thrust_only_never_raises_the_collective():
    # Low collective, large roll demand: PX4 with airmode off gives up roll, never adds thrust
    # (by hand: the roll mix −PY scaled by the collective's headroom, mean output 0.1).
    e, scale, m = _typhoon_alloc()
    r = allocation.allocate(m, e, scale, jnp.array([0.8, 0.0, 0.0]), -0.1)
    np.testing.assert_allclose(r.outputs, [0.0, 0.2, 0.15, 0.05, 0.05, 0.15], atol=1e-9)
    assert float(jnp.mean(r.outputs)) <= 0.1 + 1e-12


def test_a_failed_motor_is_removed_from_the_effectiveness_with_the_healthy_scale():
    e, scale, _ = _typhoon_alloc()
    off = jnp.array([False, False, True, False, True, False])  # first failed: motor 3
    e3 = allocation.without_first_failed(e, off)
    np.testing.assert_allclose(e3[:, 2], 0.0)
    np.testing.assert_allclose(e3[:, 4], e[:, 4])
    m3 = allocation.mix(e3, scale)
    # Without motor 3 its opposite, motor 4, carries no collective: a demand it can meet with a
    # positive output is realised exactly by the five, and motor 3 gets nothing.
    demand = jnp.array([-0.02, -0.01, 0.02])
    r = allocation.allocate(m3, e3, scale, demand, -0.45)
    assert float(r.outputs[2]) == 0.0 and not bool(r.saturated)
    np.testing.assert_allclose((e3 @ r.outputs)[:3] * scale[:3], demand, atol=1e-9)


# --- the Typhoon preset --------------------------------------------------------------------


def test_typhoon_h480_numbers_come_from_the_sdf():
    v = typhoon_h480()
    mass, _, inertia = rigid_body()
    assert mass == pytest.approx(2.02 + 6 * 0.1 + 0.015 + 6 * 0.005)
    assert float(v.mass) == pytest.approx(2.665)
    np.testing.assert_allclose(v.inertia, np.diag(inertia))
    assert float(v.thrust_coeff) == 8.54858e-06 and float(v.rotor_speed_max) == 1500.0
    assert float(v.moment_coeff / v.thrust_coeff) == pytest.approx(0.06)
    assert float(v.motor_bandwidth) == pytest.approx(80.0)
    assert float(v.motor_spin_down_ratio) == pytest.approx(0.5)
    # PX4's motor i + 1 is the SDF's rotor_i: motor 1 right and clockwise (CA_ROTOR0_KM < 0)
    assert np.degrees(float(v.arm_angles[0])) == pytest.approx(-89.2, abs=0.1)
    assert float(v.spin_signs[0]) == 1.0 and AIRFRAME_PARAMS["CA_ROTOR0_KM"] < 0
    assert float(v.thrust_to_weight()) == pytest.approx(4.41, abs=0.01)


def test_airframe_of_the_typhoon_matches_px4s_airframe_geometry():
    mine = Airframe.of(typhoon_h480())
    px4 = px4_controller().airframe
    for a, b in ((mine.px, px4.px), (mine.py, px4.py)):
        np.testing.assert_allclose(np.asarray(a) / 0.2428, b, atol=0.03)  # unit radius in PX4
    np.testing.assert_array_equal(np.sign(mine.km), np.sign(px4.km))


DT = 0.0025  # PX4's rate loop at IMU_GYRO_RATEMAX = 400 Hz


@pytest.fixture(scope="module")
def roll_steps():
    """PX4's Typhoon defaults flying ±10° roll steps from hover, calm air, no drag."""
    v = typhoon_h480().without_drag()
    c = px4_controller()
    s = math.radians(10.0)
    sc = Scenario.hover(v, duration=4.0, dt=DT)
    sc = dataclasses.replace(
        sc,
        commands=CommandSchedule(
            np.array([0.0, 1.0, 2.5]),
            np.array([[10.0, 0, 0, 0], [10.0, s, 0, 0], [10.0, -s, 0, 0]]),
        ),
    )
    tr = simulate(v, c, sc)
    t = np.asarray(tr.t)
    cmd = np.where(t >= 2.5, -s, np.where(t >= 1.0, s, 0.0))
    return t, np.asarray(tr.euler)[:, 0], roll_step(c, v, t, cmd, DT), tr


def test_typhoon_roll_steps_are_what_px4s_gains_and_filters_predict(roll_steps):
    t, flown, predicted, tr = roll_steps
    assert not bool(tr.metrics.crashed)
    assert math.degrees(np.sqrt(np.mean((flown - predicted) ** 2))) < 0.2

    def rise_and_overshoot(phi):
        w = (t >= 1.0) & (t < 2.5)
        tt, x = t[w] - 1.0, phi[w] / math.radians(10.0)
        return tt[np.argmax(x >= 0.9)] - tt[np.argmax(x >= 0.1)], x.max() - 1.0

    rise_f, over_f = rise_and_overshoot(flown)
    rise_p, over_p = rise_and_overshoot(predicted)
    assert rise_f == pytest.approx(rise_p, rel=0.1)
    assert abs(over_f - over_p) < 0.02


def test_typhoon_flies_px4s_defaults_through_the_paper_manoeuvres_and_a_gust():
    v = typhoon_h480()
    sc = Scenario.paper(v, duration=20.0, dt=0.005)
    sc = dataclasses.replace(sc, faults=Faults.none())
    m = simulate(v, px4_controller(), sc, jax.random.PRNGKey(0)).metrics
    assert not bool(m.crashed)
    assert float(np.nanmax(m.roll_max_abs_deg)) < 8.0


def test_derivative_through_the_px4_loop_matches_finite_differences():
    v = typhoon_h480()
    sc = Scenario.hover(v, duration=1.0, dt=0.005, faults=Faults.make([dict(motor=3, onset=0.3)]))

    def cost(p):
        g = dataclasses.replace(PX4Gains(), mc_rollrate_p=p, mc_roll_p=9.0)
        m = simulate(v, PX4(g), sc).metrics
        return jnp.sum(jnp.nan_to_num(m.roll_rms_deg) ** 2)

    # Forward mode (the same derivative as reverse mode, at a third of its compile time here).
    g = float(jax.jvp(cost, (0.1,), (1.0,))[1])
    h = 1e-5
    fd = (float(cost(0.1 + h)) - float(cost(0.1 - h))) / (2 * h)
    assert math.isfinite(g) and g == pytest.approx(fd, rel=1e-3)


# --- parameter files -----------------------------------------------------------------------


def test_params_file_round_trips_exactly(tmp_path):
    c = px4_controller()
    c = dataclasses.replace(
        c,
        gains=dataclasses.replace(c.gains, mc_rollrate_p=0.1 + 3e-17 + 1e-9, imu_dgyro_cutoff=41.5),
    )
    path = tmp_path / "tuned.params"
    path.write_text(params.write_text(c, c.airframe, "test"))
    back = params.read(path)
    assert back.gains == c.gains and back.airframe == c.airframe
    assert params.written_by_hexajax(path)
    rows = [r.split("\t") for r in path.read_text().splitlines() if not r.startswith("#")]
    assert all(len(r) == 5 and r[:2] == ["1", "1"] for r in rows)
    assert {r[2] for r in rows} >= {"MC_ROLLRATE_P", "CA_ROTOR5_KM", "IMU_GYRO_CUTOFF"}


def test_params_reader_takes_an_airframe_script_and_skips_what_it_does_not_model(tmp_path):
    path = tmp_path / "6011_typhoon"
    path.write_text(
        "#!/bin/sh\n. ${R}etc/init.d/rc.mc_defaults\nparam set-default MAV_TYPE 13\n"
        + "".join(f"param set-default {k} {v}\n" for k, v in AIRFRAME_PARAMS.items())
    )
    c = params.read(path)
    assert c.gains.mc_roll_p == 9.0 and c.gains.mc_rollrate_d == 0.001
    assert c.airframe == px4_controller().airframe


def test_params_at_a_range_edge_in_qgcs_float32_digits_are_accepted(tmp_path):
    path = tmp_path / "qgc.params"
    path.write_text(
        "1\t1\tMC_PITCHRATE_P\t0.600000023841857910\t9\n"
        "1\t1\tMC_ROLLRATE_P\t0.009999999776482582\t9\n"
    )
    g = params.read(path).gains
    assert (g.mc_pitchrate_p, g.mc_rollrate_p) == (0.6, 0.01)


@pytest.mark.parametrize(
    "text, message",
    [
        ("1\t1\tMC_ROLLRATE_P\t0.9\t9\n", "MC_ROLLRATE_P must be >= 0.01 and <= 0.5"),
        ("1\t1\tMC_AIRMODE\t1\t6\n", "MC_AIRMODE = 1; hexajax models MC_AIRMODE = 0 only"),
        ("1\t1\tCA_AIRFRAME\t2\t6\n", "CA_AIRFRAME = 2; hexajax models CA_AIRFRAME = 0 only"),
        ("1\t1\tCA_ROTOR2_AX\t0.1\t9\n", "tilted rotors are not modelled"),
        ("1\t1\tCA_ROTOR0_CT\t6.5\t9\n1\t1\tCA_ROTOR1_CT\t7\t9\n", "CT differ"),
        ("1\t1\tMC_ROLL_P\tabc\t9\n", "MC_ROLL_P = 'abc' is not a number"),
        ("1\t1\tCA_ROTOR_COUNT\t6\t6\n", "CA_ROTOR0_PX is not set"),
        ("1\t1\tCA_ROTOR0_PX\t1\t9\n", "sets CA_ROTOR0_PX but not CA_ROTOR_COUNT"),
        ("hello world\n", "expected 'VEHICLE COMPONENT NAME VALUE TYPE'"),
    ],
)
def test_bad_params_files_are_one_line_errors(tmp_path, text, message):
    path = tmp_path / "bad.params"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message):
        params.read(path)


# --- configs and the export command ---------------------------------------------------------


def test_px4_table_reads_an_airframe_then_single_parameters_by_px4_name():
    from hexajax.config import build

    cfg = build(
        {
            "controller": "px4+fdi",
            "vehicle": {"preset": "typhoon_h480"},
            "px4": {"airframe": "typhoon_h480", "MC_ROLLRATE_P": 0.1, "imu_gyro_cutoff": 40.0},
        }
    )
    c = cfg.controller
    assert c.kind == "px4" and c.features.fdi
    assert (c.gains.mc_rollrate_p, c.gains.mc_roll_p, c.gains.imu_gyro_cutoff) == (0.1, 9.0, 40.0)
    assert c.airframe == px4_controller().airframe
    assert float(cfg.vehicle.mass) == pytest.approx(2.665)


@pytest.mark.parametrize(
    "table, message",
    [
        ({"MC_ROLLRATE_P": 0.9}, "px4.MC_ROLLRATE_P: must be >= 0.01 and <= 0.5"),
        ({"MC_ROLLRATE_P": 0.1, "mc_rollrate_p": 0.2}, "name the same parameter"),
        ({"airframe": "iris"}, "px4.airframe: .*allowed: typhoon_h480"),
        ({"MC_FOO": 1.0}, "px4.MC_FOO: not a PX4 parameter hexajax models"),
        ({"params": "missing.params"}, "px4.params: file not found"),
    ],
)
def test_bad_px4_tables_are_one_line_errors(table, message):
    from hexajax.config import build

    with pytest.raises(ConfigError, match=message):
        build({"controller": "px4", "px4": table})


def _gains_json(tmp_path, controller="px4"):
    import json

    from hexajax.config import vehicle_table
    from hexajax.gains_file import gains_table
    from hexajax.px4.params import airframe_table

    c = px4_controller()
    tuned = dataclasses.replace(c.gains, mc_rollrate_p=0.1, mc_roll_p=7.5)
    doc = dict(
        controller=controller,
        tuned=gains_table(tuned),
        px4=airframe_table(c),
        vehicle=vehicle_table(typhoon_h480()),
    )
    path = tmp_path / "gains.json"
    path.write_text(json.dumps(doc))
    return path, tuned


def test_export_writes_the_tuned_gains_and_geometry_and_reads_back_identically(tmp_path, capsys):
    from hexajax.cli import main

    path, tuned = _gains_json(tmp_path)
    assert main(["export", "--px4", str(path)]) == 0
    out = tmp_path / "px4.params"
    assert f"wrote {out} (48 PX4 parameters" in capsys.readouterr().out
    back = params.read(out)
    assert back.gains == dataclasses.replace(tuned, outer=back.gains.outer)
    assert back.airframe == px4_controller().airframe
    # never silently replaced; --force replaces only a file hexajax wrote
    assert main(["export", "--px4", str(path)]) == 2
    assert "exists; --force replaces it" in capsys.readouterr().err
    assert main(["export", "--px4", str(path), "--force"]) == 0
    foreign = tmp_path / "mine.params"
    foreign.write_text("1\t1\tMC_ROLL_P\t6.5\t9\n")
    assert main(["export", "--px4", str(path), "--out", str(foreign), "--force"]) == 2
    assert "not written by hexajax" in capsys.readouterr().err
    assert foreign.read_text() == "1\t1\tMC_ROLL_P\t6.5\t9\n"


def test_export_refuses_gains_of_another_controller(tmp_path, capsys):
    from hexajax.cli import main

    path, _ = _gains_json(tmp_path, controller="tdc")
    assert main(["export", "--px4", str(path)]) == 2
    err = capsys.readouterr().err
    assert "holds 'tdc' gains; only px4 gains export" in err and "Traceback" not in err


def test_a_px4_cutoff_above_the_loops_nyquist_edge_is_refused():
    from hexajax.config import build

    with pytest.raises(ConfigError, match=r"px4.IMU_GYRO_CUTOFF: at most 45 Hz"):
        build({"controller": "px4", "px4": {"IMU_GYRO_CUTOFF": 80.0}})
    build({"controller": "px4", "dt": 0.0025, "duration": 1.0, "px4": {"IMU_GYRO_CUTOFF": 80.0}})


def test_a_full_qgroundcontrol_dump_reads_only_the_rotors_in_use(tmp_path):
    """Unused CA_ROTOR slots (another CT, a tilt) are ignored as PX4 ignores them; lower-case
    names are PX4's names; other components' rows are skipped (issue 29 #5)."""
    text = (ROOT / "examples" / "typhoon_h480.params").read_text()
    text += "".join(f"1\t1\tCA_ROTOR{i}_CT\t10\t9\n" for i in range(6))
    text += "".join(
        f"1\t1\tCA_ROTOR{i}_CT\t6.5\t9\n1\t1\tCA_ROTOR{i}_PX\t0\t9\n" for i in range(6, 12)
    )
    # A tilt on an unused slot, another component's row, the same value again in lower case.
    text += "1\t1\tCA_ROTOR9_AX\t0.5\t9\n1\t154\tMC_ROLL_P\t1\t9\n1\t1\tmc_pitch_p\t9.0\t9\n"
    text += "1\t1\tCA_ROTOR7_PY\t0\t6\n"  # an unused slot's type is PX4's business
    path = tmp_path / "full.params"
    path.write_text(text)
    c = params.read(path)
    assert c.airframe.n_rotors == 6 and float(c.gains.mc_pitch_p) == 9.0
    plain = params.read(ROOT / "examples" / "typhoon_h480.params")
    assert float(c.gains.mc_roll_p) == float(plain.gains.mc_roll_p)  # not component 154's 1


def test_a_non_finite_rotor_command_ends_the_flight_as_non_finite():
    """A singular mix (every KM 0: the reader refuses it, built here by hand) gives NaN rotor
    commands from the first step: the flight ends as non_finite, never as a ground crash."""
    v = typhoon_h480()
    frame = Airframe.of(v)
    broken = dataclasses.replace(
        px4_controller(), airframe=Airframe(frame.px, frame.py, (0.0,) * 6)
    )
    sc = Scenario.hover(v, duration=0.5)
    m = simulate_metrics(v, broken, sc, jax.random.PRNGKey(0))
    assert bool(m.crashed) and CRASH_REASONS[int(m.crash_reason)] == "non_finite"
    assert float(m.crash_time_s) <= 0.02


def test_a_tune_at_a_coarse_dt_searches_cutoffs_only_up_to_the_loops_edge():
    """At dt 0.02 (edge 22.5 Hz) imu_gyro_cutoff's tuning range [5, 45] Hz ends at 22.5, and a
    warning says so (issue 29 #7)."""
    import warnings

    from tuning import config as tune_config
    from tuning.params import GainSpace

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cfg = tune_config.build(
            {
                "controller": "px4",
                "flight": {"dt": 0.02, "duration": 4.0},
                "px4": {"IMU_GYRO_CUTOFF": 20.0, "IMU_DGYRO_CUTOFF": 10.0},
                "free": ["imu_gyro_cutoff", "mc_roll_p"],
            }
        )
    assert any(
        "px4.imu_gyro_cutoff is tuned in [5, 22.5] Hz, not [5, 45]" in str(w.message)
        for w in caught
    )
    space = GainSpace.for_controller(cfg.controller, cfg.vehicle, cfg.free, cfg.flight.dt)
    assert space.bounds("px4.imu_gyro_cutoff")[1][0] == 22.5
