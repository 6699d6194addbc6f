"""Fault detection and isolation inside the scan, the fault-aware allocator, and position hold."""

import math

import jax
import numpy as np
import pytest

import hexajax as hj
from hexajax.control import make, parse

V = hj.VehicleParams.default()
ONSET = 1.0


def _hover(faults=None, turbulence=0.0, gust=(0.0, 0.0, 0.0), duration=3.0, commands=None):
    wind = hj.Wind(
        turbulence_w20=turbulence,
        gust_amplitude=np.asarray(gust, float),
        gust_onset=1.0,
        gust_duration=1.0,
    )
    sc = hj.Scenario.hover(V, duration=duration, faults=faults or hj.Faults.none(), wind=wind)
    # The same windows for every member (an ensemble needs equal shapes): before / after 1 s.
    sc = hj.pytree.replace(sc, window_edges=np.array([0.0, ONSET, duration]))
    return sc if commands is None else hj.pytree.replace(sc, commands=commands)


@pytest.fixture(scope="module")
def single_faults():
    """Each rotor dead (F1) and reversed (F4) at 1 s, in light and moderate turbulence, and
    fault-free flights in severe turbulence: one compiled ensemble of TDC + FDI."""
    light, moderate, severe = (hj.wind.TURBULENCE_W20[k] for k in ("light", "moderate", "severe"))
    rows, scenarios = [], []
    for rotor in range(1, V.n_rotors + 1):
        for kind, entry in (("F1", {}), ("F4", dict(alpha=1.0, reversed=True))):
            for w20 in (light, moderate):
                rows.append((rotor, kind))
                scenarios.append(
                    _hover(hj.Faults.make([dict(motor=rotor, onset=ONSET, **entry)]), w20)
                )
    for _ in range(8):
        rows.append((0, "none"))
        scenarios.append(_hover(turbulence=severe))
    keys = np.asarray(jax.random.split(jax.random.PRNGKey(3), len(rows)))
    metrics = hj.simulate_ensemble(V, make("tdc+fdi", vehicle=V), hj.stack(scenarios), keys)
    return rows, jax.tree.map(np.asarray, metrics)


def test_fdi_isolates_the_faulty_rotor_and_nothing_else(single_faults):
    rows, m = single_faults
    for i, (rotor, kind) in enumerate(rows):
        expected = 0 if rotor == 0 else 1 << (rotor - 1)
        assert int(m.fdi_rotors[i]) == expected, (rotor, kind, int(m.fdi_rotors[i]))
        assert int(m.fdi_false_alarms[i]) == 0
        if rotor:
            assert 0.0 < float(m.fdi_delay_s[i]) < 0.4, (rotor, kind, float(m.fdi_delay_s[i]))
            assert int(m.fdi_missed[i]) == 0


def test_fault_aware_allocation_survives_every_reversed_rotor(single_faults):
    rows, m = single_faults
    reversed_rotor = [i for i, (_, kind) in enumerate(rows) if kind == "F4"]
    assert not m.crashed[reversed_rotor].any()
    # 7.6° at the default 0.2 s persistence, which keeps healthy rotors on with typical to harsh
    # sensing (docs/robust_tuning.md); 2.1° at 0.1 s, which isolates one in a fifth of them.
    assert m.roll_rms_deg[reversed_rotor, -1].max() < 8.0


def test_without_fdi_a_reversed_rotor_crashes_and_nothing_is_isolated():
    sc = _hover(hj.Faults.make([dict(motor=2, onset=ONSET, alpha=1.0, reversed=True)]))
    m = hj.simulate_metrics(V, make("tdc", vehicle=V), sc)
    assert bool(m.crashed) and int(m.fdi_rotors) == 0 and int(m.fdi_missed) == 1


def test_controller_specs_parse_and_refuse_unknown_features():
    assert parse("pid+fdi+hold") == ("pid", hj.control.Features("wls", True, True))
    assert make("tdc+wls", vehicle=V).features.allocator == "wls"
    with pytest.raises(ValueError, match="unknown feature 'fid'"):
        make("tdc+fid", vehicle=V)
    with pytest.raises(ValueError, match="fdi: needs the wls allocator"):
        hj.control.Features("clip", fdi=True)


def test_fdi_gains_are_tunable_only_where_read():
    from tuning.params import catalogue

    assert "outer.fdi.threshold" in catalogue(make("tdc+fdi", vehicle=V))
    assert "outer.fdi.threshold" not in catalogue(make("tdc", vehicle=V))
    assert "outer.position.kp" in catalogue(make("pid+hold", vehicle=V))


def _with_position_gains(controller, **gains):
    g = controller.gains
    position = hj.pytree.replace(g.outer.position, **gains)
    outer = hj.pytree.replace(g.outer, position=position)
    return hj.pytree.replace(controller, gains=hj.pytree.replace(g, outer=outer))


def _fast_tdc(spec):
    """The TDC with an attitude loop of 4 rad/s (the paper's 1–1.5 rad/s is too slow for a
    position loop of useful bandwidth; tuned TDC gains reach 12 rad/s, README)."""
    c = make(spec, vehicle=V)
    return hj.pytree.replace(
        c,
        gains=hj.pytree.replace(c.gains, omega_n=np.array([4.0, 4.0]), tau=np.array([30.0, 30.0])),
    )


def _distance(tr):
    return np.asarray(tr.t), np.hypot(*np.asarray(tr.position)[:, :2].T)


def test_position_hold_returns_to_the_set_point_after_a_gust():
    """A 1−cos gust of (5, 3) m/s for 1 s pushes the vehicle off; with a 4 rad/s attitude loop
    and position gains kp 1, velocity kp 3, ki 0.5, position hold brings it back within
    0.5 m of the set point 2 s after the gust has passed and within 0.3 m 6 s after; attitude
    hold alone drifts away."""
    sc = _hover(gust=(5.0, 3.0, 0.0), duration=9.0)
    hold = _with_position_gains(_fast_tdc("tdc+hold"), kp=1.0, velocity_kp=3.0, velocity_ki=0.5)
    t, off_hold = _distance(hj.simulate(V, hold, sc))
    _, off_free = _distance(hj.simulate(V, _fast_tdc("tdc"), sc))
    assert off_hold.max() > 0.2  # the gust did push it
    assert off_hold[t >= 4.0].max() < 0.5, off_hold[t >= 4.0].max()
    assert off_hold[t >= 8.0].max() < 0.3, off_hold[t >= 8.0].max()
    assert off_free[t >= 4.0].min() > 1.0


def test_default_position_gains_hold_the_paper_tdc():
    """The default position gains are slow enough for the paper's TDC (ω_n 1–1.5 rad/s), whose
    slow attitude loop lets the same gust push it 4.6 m away; it swings back (within 2.5 m
    after 10 s: a lightly damped position loop, the cost of that attitude loop)."""
    tr = hj.simulate(V, make("tdc+hold", vehicle=V), _hover(gust=(5.0, 3.0, 0.0), duration=12.0))
    t, off = _distance(tr)
    assert not bool(tr.metrics.crashed) and off.max() < 5.0 and off[t >= 11.0].max() < 2.5
    assert float(tr.metrics.horizontal_max_dev_m[0]) == pytest.approx(off.max(), rel=0.05)


def test_position_hold_flies_to_a_waypoint():
    commands = hj.CommandSchedule.waypoints([0.0, 1.0], [(0.0, 0.0), (4.0, -3.0)])
    hold = _with_position_gains(_fast_tdc("tdc+hold"), kp=1.0, velocity_kp=3.0, velocity_ki=0.5)
    tr = hj.simulate(V, hold, _hover(duration=8.0, commands=commands))
    end = np.asarray(tr.position)[-1]
    assert math.hypot(end[0] - 4.0, end[1] + 3.0) < 0.3 and abs(end[2] - 10.0) < 0.2


def test_false_alarms_count_in_the_tuning_cost(single_faults):
    from tuning.objective import CostWeights, member_costs

    _, m = single_faults
    clean = jax.tree.map(lambda x: x[-1:], m)  # a fault-free member
    alarmed = hj.pytree.replace(clean, fdi_false_alarms=np.array([2], np.int32))
    weights = CostWeights()
    extra = np.asarray(member_costs(alarmed, weights) - member_costs(clean, weights))
    np.testing.assert_allclose(extra, 2 * weights.false_alarm)


def test_tune_configs_take_controller_specs_and_fdi_gains():
    from hexajax.errors import ConfigError
    from tuning import config as tune_config

    cfg = tune_config.build(
        {
            "controller": "tdc+fdi",
            "method": "cmaes",
            "free": ["omega_n", "outer.fdi.threshold", "outer.fdi.persistence"],
        }
    )
    assert cfg.controller.features.fdi and "outer.fdi.threshold" in cfg.free
    with pytest.raises(ConfigError, match="controller: unknown feature 'fdx'"):
        tune_config.build({"controller": "tdc+fdx"})
    with pytest.raises(ConfigError, match="free: unknown gain 'outer.fdi.threshold'"):
        tune_config.build({"controller": "tdc", "free": ["outer.fdi.threshold"]})
