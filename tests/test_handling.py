"""Handling-quality metrics against the closed forms of a second-order loop."""

import numpy as np
import pytest

from hexajax.handling import AXES, step_metrics

STEP_AT = 0.5


def _second_order(zeta, wn, dt=0.02, duration=4.0):
    """Unit step at STEP_AT of ω_n² / (s² + 2ζω_n s + ω_n²), exactly (underdamped)."""
    t = np.arange(0.0, duration, dt)
    s = np.clip(t - STEP_AT, 0.0, None)
    wd = wn * np.sqrt(1 - zeta**2)
    y = 1 - np.exp(-zeta * wn * s) * (np.cos(wd * s) + zeta / np.sqrt(1 - zeta**2) * np.sin(wd * s))
    return t, 5.0 * y  # a 5° step


@pytest.mark.parametrize("zeta, wn", [(0.3, 12.0), (0.5, 10.0), (0.7, 6.0)])
def test_step_metrics_of_a_second_order_loop(zeta, wn):
    t, y = _second_order(zeta, wn)
    m = step_metrics(t, y, STEP_AT)
    assert m["change"] == pytest.approx(5.0, rel=1e-3)
    overshoot = 100 * np.exp(-np.pi * zeta / np.sqrt(1 - zeta**2))
    assert m["overshoot_pct"] == pytest.approx(overshoot, abs=0.5)
    bandwidth = wn * np.sqrt(1 - 2 * zeta**2 + np.sqrt(4 * zeta**4 - 4 * zeta**2 + 2))
    assert m["bandwidth_rad_s"] == pytest.approx(bandwidth, rel=0.02)
    # the 10–90 % rise time, from the same response sampled 100× finer
    tf, yf = _second_order(zeta, wn, dt=0.0002)
    rise = tf[np.argmax(yf >= 4.5)] - tf[np.argmax(yf >= 0.5)]
    assert m["rise_s"] == pytest.approx(rise, abs=0.004)
    assert 0 < m["settling_s"] < 4.0 / (zeta * wn)


def test_a_softer_loop_has_a_lower_bandwidth_and_a_longer_rise():
    stiff = step_metrics(*_second_order(0.7, 10.0), STEP_AT)
    soft = step_metrics(*_second_order(0.7, 5.0), STEP_AT)
    assert soft["bandwidth_rad_s"] == pytest.approx(stiff["bandwidth_rad_s"] / 2, rel=0.03)
    assert soft["rise_s"] == pytest.approx(2 * stiff["rise_s"], rel=0.03)


def test_a_response_that_has_not_settled_has_no_bandwidth():
    t, y = _second_order(0.05, 3.0)  # lightly damped: still ringing at the end
    m = step_metrics(t, y, STEP_AT)
    assert m["settling_s"] is None and m["bandwidth_rad_s"] is None
    flat = step_metrics(t, np.zeros_like(t), STEP_AT)  # no response at all
    assert flat["rise_s"] is None and flat["bandwidth_rad_s"] is None


def test_a_tune_that_softens_the_loop_is_flagged_in_its_verdict():
    from tuning.evaluation import handling_summary

    def rows(roll, pitch, overshoot=10.0):
        return {
            axis: {
                "bandwidth_rad_s": bw,
                "rise_s": None if bw is None else 2.0 / bw,
                "overshoot_pct": overshoot,
                "final_deg": 5.0,
            }
            for axis, bw in (("roll", roll), ("pitch", pitch))
        }

    crisper = handling_summary({"start": rows(2.0, 2.0), "tuned": rows(6.0, 6.0)}, 0.8)
    assert crisper["flags"] == []
    softer = handling_summary({"start": rows(6.0, 6.0), "tuned": rows(5.5, 3.0)}, 0.8)
    assert len(softer["flags"]) == 1 and "SOFTER pitch loop" in softer["flags"][0]
    assert "6.0 -> 3.0 rad/s" in softer["flags"][0]
    lost = handling_summary({"start": rows(6.0, 6.0), "tuned": rows(None, 6.0)}, 0.8)
    assert "roll loop no longer settles" in lost["flags"][0]
    off = handling_summary({"start": rows(6.0, 6.0), "tuned": rows(1.0, 1.0)}, 0.0)
    assert off["flags"] == []


def test_an_underdamped_tune_is_flagged_in_its_verdict():
    from tuning.config import LEVEL1_OVERSHOOT_PCT
    from tuning.evaluation import handling_summary

    def rows(overshoot):
        return {
            a: {"bandwidth_rad_s": 6.0, "rise_s": 0.3, "overshoot_pct": overshoot} for a in AXES
        }

    steps = {"start": rows(5.0), "tuned": rows(34.7)}
    flags = handling_summary(steps, 0.8, LEVEL1_OVERSHOOT_PCT)["flags"]
    assert [f.split(" loop")[0] for f in flags] == ["UNDERDAMPED roll", "UNDERDAMPED pitch"]
    assert "34.7 % > 30.9 % allowed" in flags[0] and "the start's: 5.0 %" in flags[0]
    assert handling_summary(steps, 0.8, 35.0)["flags"] == []  # at or under the bound
    assert handling_summary(steps, 0.8, 0.0)["flags"] == []  # 0: not checked
    unsettled = {"start": rows(5.0), "tuned": rows(None)}  # a crash: no overshoot to judge
    assert handling_summary(unsettled, 0.0, 30.9)["flags"] == []


def test_level1_overshoot_is_a_second_order_loop_at_damping_035():
    from tuning.config import LEVEL1_DAMPING, LEVEL1_OVERSHOOT_PCT

    t, y = _second_order(LEVEL1_DAMPING, 8.0, dt=0.001)
    overshoot = step_metrics(t, y, STEP_AT)["overshoot_pct"]
    assert overshoot == pytest.approx(LEVEL1_OVERSHOOT_PCT, abs=0.06)


def test_an_unsettled_or_broken_response_is_read_against_the_command():
    t, y = _second_order(0.7, 6.0)
    ramp = np.where(t > STEP_AT, (t - STEP_AT) * 3.0, 0.0)  # never settles, tail above 5°
    m = step_metrics(t, ramp, STEP_AT, command=5.0)
    assert m["settling_s"] is None and m["bandwidth_rad_s"] is None
    assert m["rise_s"] == pytest.approx(4.0 / 3.0, abs=0.03)  # 0.5° to 4.5° at 3°/s
    broken = y.copy()
    broken[100:] = np.nan
    assert all(v is None for v in step_metrics(t, broken, STEP_AT, command=5.0).values())


def test_the_handling_flight_reads_the_loop_not_the_sensor_noise():
    """Noisy sensing scattered one loop's rise and overshoot between keys (a PX4 pitch rise of
    0.13 s or 2.48 s): the handling flight is quiet, the same for every key, and still flies
    the sensors' filters and estimator (its rise differs from the true state's)."""
    import dataclasses

    import jax

    from hexajax import handling
    from hexajax.control import make
    from hexajax.sensors import RANDOM_FIELDS, Sensors, stack_presets
    from hexajax.vehicle import VehicleParams

    vehicle = VehicleParams.default()
    controller = make("indi", vehicle=vehicle)
    typical = Sensors.preset("typical")
    assert handling.quiet(None) is None
    quiet = handling.quiet(typical)
    assert all(float(getattr(quiet, f)) == 0.0 for f in RANDOM_FIELDS)
    assert quiet == dataclasses.replace(typical, **dict.fromkeys(RANDOM_FIELDS, 0.0))
    stacked = stack_presets(["typical", "harsh"])  # a member-stacked model: shapes, types kept
    for a, b in zip(jax.tree.leaves(handling.quiet(stacked)), jax.tree.leaves(stacked)):
        assert np.shape(a) == np.shape(b) and np.asarray(a).dtype == np.asarray(b).dtype
    assert all(not np.any(getattr(handling.quiet(stacked), f)) for f in RANDOM_FIELDS)

    def fly(seed, sensors=typical):
        return handling.fly(vehicle, controller, key=jax.random.PRNGKey(seed), sensors=sensors)

    first = fly(0)
    assert fly(1) == first
    assert first["roll"]["rise_s"] is not None and first["roll"]["bandwidth_rad_s"] is not None
    truth = fly(0, None)
    # The sensing dynamics are flown: measured 2.21 s against the true state's 1.89 s.
    assert abs(truth["roll"]["rise_s"] - first["roll"]["rise_s"]) > 0.1
