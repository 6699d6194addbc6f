"""Envelopes, the risk-aware objective and certification (tuning/envelope.py, tuning/certify.py,
``hexajax certify``): draws inside the envelope and reproducible, CVaR against a hand
computation and its gradient, a certificate's verdict against its table, and a worst case that
``hexajax simulate`` flies to the same numbers."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

import hexajax as hj
from hexajax.config import build as simulate_config
from hexajax.config import load as load_toml
from hexajax.control import make
from hexajax.ensemble import Flight
from hexajax.errors import ConfigError
from tuning import certificate_files, certify, envelope
from tuning.objective import CostWeights, aggregate, cvar, member_bars

V = hj.VehicleParams.default()
SMALL = envelope.Envelope(
    faults=("F1:3", "F2:2:0.5"),
    sensors=("ideal",),
    onset_s=(1.0, 1.5),
    turbulence_w20=(0.0, 7.7),
    gust_m_s=(0.0, 2.0),
    shear_w20=(0.0, 3.0),
    mass_scale=(0.95, 1.05),
    inertia_scale=(0.8, 1.2),
    thrust_scale=(0.95, 1.05),
    motor_lag_scale=(0.8, 1.25),
)
FLIGHT = Flight(duration=3.0)
# Every continuous axis a range: the default envelope's vehicle axes are points
WIDE = dataclasses.replace(envelope.DEFAULT, thrust_scale=(0.9, 1.1), motor_lag_scale=(0.7, 1.3))


def test_draws_fill_the_envelope_reproducibly_and_streams_differ():
    rows = envelope.draw(WIDE, 64, 0, 0)
    for name, (lo, hi) in WIDE.ranges().items():
        assert rows[name].between(lo, hi).all(), name
        # low discrepancy: every quarter of each range is visited
        quarters = np.floor((rows[name] - lo) / (hi - lo) * 4).clip(0, 3)
        assert set(quarters) == {0, 1, 2, 3}, name
    assert set(rows["sensors"]) == {"typical", "harsh"}
    assert set(rows["faults"]) == set(WIDE.faults)
    again = envelope.draw(WIDE, 64, 0, 0)
    assert rows.equals(again)
    other = envelope.draw(WIDE, 64, 0, 1)
    assert not np.allclose(rows["inertia_scale"], other["inertia_scale"])
    corners = envelope.corners(SMALL)
    assert len(corners) == 2 * 1 * 2 * 2 * 2 * 2  # faults × sensors × four airframe ranges
    assert set(corners["inertia_scale"]) == {0.8, 1.2} and (corners["turbulence_w20"] == 7.7).all()
    assert set(corners["motor_lag_scale"]) == {0.8, 1.25}
    # a range that is a point gives one corner, not two equal ones
    assert len(envelope.corners(dataclasses.replace(SMALL, mass_scale=(1.0, 1.0)))) == 16


def test_vehicle_axes_at_a_point_take_no_dimension_of_the_sampler():
    """An envelope whose rotor thrust and motor lag ranges are points (the default) draws the
    members it drew before those axes existed: the 8-dimensional spread, column for column."""
    rows = envelope.draw(envelope.DEFAULT, 32, 5, 2)
    u = envelope.spread(32, 8, np.random.default_rng([5, 2]))
    before = ("onset_s", "turbulence_w20", "gust_m_s", "shear_w20", "mass_scale", "inertia_scale")
    for j, name in enumerate(before, start=2):
        lo, hi = getattr(envelope.DEFAULT, name)
        np.testing.assert_array_equal(rows[name], lo + (hi - lo) * u[:, j])
    assert (rows["thrust_scale"] == 1.0).all() and (rows["motor_lag_scale"] == 1.0).all()
    wide = envelope.draw(WIDE, 32, 5, 2)
    assert wide["thrust_scale"].nunique() == 32 and not wide["onset_s"].equals(rows["onset_s"])


@pytest.mark.parametrize("n", [32, 1024])
@pytest.mark.parametrize("env", [envelope.DEFAULT, WIDE], ids=["default", "vehicle axes"])
def test_no_two_axes_of_a_draw_are_correlated(n, env):
    # the Halton sequence this replaced paired mass with inertia at r ≈ 0.68 over its first draws
    ranged = [k for k, (lo, hi) in env.ranges().items() if hi > lo]
    for seed, stream in [(0, 0), (1, 3), (7, 2)]:
        rows = envelope.draw(env, n, seed, stream)
        columns = [rows[name].to_numpy(float) for name in ranged]
        for name in ("sensors", "faults"):
            options = getattr(env, name)
            columns.append(rows[name].map({o: i for i, o in enumerate(options)}).to_numpy(float))
        r = np.abs(np.corrcoef(np.stack(columns)) - np.eye(len(columns)))
        # 12 dimensions at 32 draws: the categorical axes, each quantised after the
        # decorrelation, pair at up to |r| 0.16 (seed 0: sensors with faults; docs/robust_tuning.md)
        bound = 0.2 if env is WIDE and n == 32 else 0.1
        assert r.max() < bound, (seed, stream, r.max())
        # and each axis still covers its range evenly (the reordering keeps the values)
        for name in ranged:
            lo, hi = getattr(env, name)
            counts = np.bincount(
                ((rows[name] - lo) / (hi - lo) * 8).astype(int).clip(0, 7), minlength=8
            )
            assert counts.min() >= n // 8 - 1, (name, counts)


def test_envelope_table_errors_are_one_line_naming_the_key():
    read = envelope.read
    spec = read({"inertia_scale": [0.6, 1.4], "faults": ["F1:*"], "test": 8}, 6.0, 6)
    assert spec.envelope.inertia_scale == (0.6, 1.4) and len(spec.envelope.faults) == 6
    assert spec.count("test") == 8
    assert read(spec.as_table(), 6.0, 6) == spec
    cases = [
        ({"inertia_scale": [1.4, 0.6]}, "envelope.inertia_scale: expected 0.5 <= low"),
        ({"inertia_scale": 1.3}, "envelope.inertia_scale: expected [low, high]"),
        ({"faults": ["F9:1"]}, "envelope.faults"),
        ({"sensors": ["noisy"]}, "envelope.sensors"),
        ({"train": 0}, "envelope.train"),
        ({"bogus": 1}, "envelope: unknown key 'bogus'"),
        ({"onset_s": [1.0, 5.5]}, "envelope.onset_s: the last fault starts"),
    ]
    for table, message in cases:
        with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace(".", r"\.")):
            read(table, 6.0, 6)


def test_cvar_and_blend_against_hand_computation_and_gradient():
    costs = jnp.array([1.0, 9.0, 3.0, 7.0, 5.0])
    assert float(cvar(costs, 0.4)) == pytest.approx(8.0)  # worst 2 of 5
    assert float(cvar(costs, 0.01)) == pytest.approx(9.0)  # at least one member
    w = CostWeights(risk="blend", alpha=0.4, blend=0.25)
    assert float(aggregate(costs, w)) == pytest.approx(0.25 * 5.0 + 0.75 * 8.0)
    grad = jax.grad(lambda c: cvar(c, 0.4))(costs)
    np.testing.assert_allclose(grad, [0.0, 0.5, 0.0, 0.5, 0.0])  # only the tail moves it


def test_excess_trains_the_members_over_the_bar_alone():
    costs = jnp.array([10.0, 40.0, 25.0, 60.0])
    bars = jnp.array([30.0, 30.0, 20.0, 30.0])  # per member: their post-fault windows differ
    w = CostWeights(risk="excess")
    assert float(aggregate(costs, w, bars)) == pytest.approx((0.0 + 10.0 + 5.0 + 30.0) / 4)
    grad = jax.grad(lambda c: aggregate(c, w, bars))(costs)
    np.testing.assert_allclose(grad, [0.0, 0.25, 0.25, 0.25])  # a passing member: no pull


def test_one_compiled_aggregate_serves_every_risk_measure_and_weight():
    # The compiled cost takes the weights and the risk measure traced (Weighting): a tune of
    # "mean" after one of "cvar" reuses the rollout's compiled gradient. Only alpha is static.
    costs = jnp.array([1.0, 9.0, 3.0, 7.0, 5.0])
    bars = jnp.full(5, 4.0)
    compiled = jax.jit(aggregate)
    expected = {
        "mean": 5.0,
        "cvar": 8.0,
        "blend": 0.25 * 5.0 + 0.75 * 8.0,
        "excess": (0.0 + 5.0 + 0.0 + 3.0 + 1.0) / 5,
    }
    for risk, value in expected.items():
        w = CostWeights(risk=risk, alpha=0.4, blend=0.25, altitude=3.0 if risk == "cvar" else 10.0)
        assert float(compiled(costs, w.weighting(), bars)) == pytest.approx(value), risk
        assert float(aggregate(costs, w, bars)) == pytest.approx(value), risk
    assert compiled._cache_size() == 1  # one compile for the four
    compiled(costs, CostWeights(alpha=0.6).weighting(), bars)
    assert compiled._cache_size() == 2  # the CVaR's member count is a shape: a new compile
    with pytest.raises(ValueError, match="bars"):  # its excess share may be traced: not guessed
        aggregate(costs, CostWeights().weighting())


def test_excess_bar_is_the_cost_of_flying_at_bar_deg_on_both_axes():
    # A member at bar_deg RMS on both axes over its post-fault window costs exactly its bar.
    t0, t1, bar = 2.5, 6.0, 4.0
    metrics = SimpleNamespace(
        t_start=jnp.array([[0.0, t0]]),
        t_end=jnp.array([[t0, t1]]),
        tracking_cost_deg2s=jnp.array([[0.0, 2 * bar**2 * (t1 - t0)]]),
    )
    bars = member_bars(metrics, CostWeights(bar_deg=bar))
    assert float(bars[0]) == pytest.approx(float(metrics.tracking_cost_deg2s[0, 1]))


def test_overshoot_term_charges_the_members_median_beyond_the_bound():
    from tuning.objective import overshoot_excess, overshoot_pct

    # Three members' peaks past the +5° steps before the fault (window 1): roll, pitch [deg].
    past = jnp.array([[0.5, 1.0], [2.0, 1.5], [0.0, 2.5]])
    metrics = SimpleNamespace(
        roll_past_deg=jnp.stack([past[:, 0] + 9.0, past[:, 0], past[:, 0] + 9.0], -1),
        pitch_past_deg=jnp.stack([past[:, 1] + 9.0, past[:, 1], past[:, 1] + 9.0], -1),
    )  # windows 0 and 2 (whole flight, after the fault) must not count
    np.testing.assert_allclose(overshoot_pct(metrics), 100.0 * past / 5.0)  # % of the step
    # medians: roll 10 % (member 0), pitch 30 % (member 1)
    assert float(overshoot_excess(metrics, 5.0)) == pytest.approx(5.0**2 + 25.0**2)
    assert float(overshoot_excess(metrics, 30.0)) == 0.0  # at or under the bound: nothing

    def total(roll):
        roll_only = SimpleNamespace(roll_past_deg=roll, pitch_past_deg=0.0 * roll)
        return overshoot_excess(roll_only, 5.0)

    slope = jax.grad(total)(metrics.roll_past_deg)  # the median member alone: 2 × 5 % × 100 / 5°
    np.testing.assert_allclose(slope[:, 1], [2 * 5.0 * 100.0 / 5.0, 0.0, 0.0])
    np.testing.assert_array_equal(slope[:, [0, 2]], 0.0)


def test_pass_rate_bound_is_clopper_pearson_and_splits_draws_from_corners():
    from scipy.stats import binom

    low = certify.lower_bound(97, 100)
    assert binom.sf(96, 100, low) == pytest.approx(0.05, rel=1e-6)  # P(≥ 97 | p_L) = 5 %
    assert certify.lower_bound(100, 100) == pytest.approx(0.05 ** (1 / 100))  # closed form
    assert certify.lower_bound(0, 10) == 0.0
    rows = pd.DataFrame(
        {"kind": ["draw"] * 4 + ["corner"] * 2, "passed": [True, True, True, False, False, True]}
    )
    rates = certify.pass_rates_by_kind(rows)
    assert rates["pass_rate_draws"] == 0.75 and rates["pass_rate_corners"] == 0.5
    assert rates["pass_rate_draws_lower"] == pytest.approx(certify.lower_bound(3, 4))


@pytest.fixture(scope="module")
def small_certificate():
    tdc = hj.TDC.paper(V)
    return certify.certify(tdc, V, SMALL, n=12, seed=3, flight=FLIGHT)


def test_certificate_judges_member_by_member(small_certificate, tmp_path):
    cert = small_certificate
    t = cert.table
    assert len(t) == 12 + len(envelope.corners(SMALL))
    worst = np.maximum(t["roll_rms_deg"], t["pitch_rms_deg"])
    np.testing.assert_array_equal(t["passed"], ~t["crashed"] & (worst < 5.0))
    s = cert.summary()
    ok = t[t["feasible"]]
    assert s["pass_rate"] == pytest.approx(ok["passed"].mean())
    assert s["crashes"] == int(ok["crashed"].sum())
    assert s["worst_cost"] == pytest.approx(ok["cost"].max())
    assert s["overshoot_pct"]["roll"] == {"median": 0.0, "p95": 0.0}  # the paper's slow loop
    assert cert.certified == (s["pass_rate"] >= 0.95 and s["crashes"] == 0)
    strict = certify.certify(
        hj.TDC.paper(V),
        V,
        SMALL,
        n=12,
        seed=3,
        flight=FLIGHT,
        thresholds=certify.Thresholds(rms_deg=1e-3),
    )
    assert not strict.certified and "pass rate" in strict.reasons[0]
    # An underdamped loop: each member's overshoot before its fault is its own replayed flight's.
    paper = hj.TDC.paper(V).gains
    lively = dataclasses.replace(paper, omega_n=np.full(2, 8.0), zeta=np.full(2, 0.3))
    ringing = certify.certify(hj.TDC(lively), V, SMALL, n=12, seed=3, flight=FLIGHT)
    rows = ringing.table
    pitch = ringing.summary()["overshoot_pct"]["pitch"]  # its step is at 0.5 s, before onsets
    assert pitch["median"] == pytest.approx(np.median(rows["overshoot_pitch_pct"]))
    assert 1.0 < pitch["median"] <= pitch["p95"] < 100.0
    row = rows.iloc[int(np.argmax(rows["overshoot_pitch_pct"]))]
    text = certificate_files.case_toml(row, FLIGHT, V, hj.TDC(lively), 3)
    path = tmp_path / "case.toml"
    path.write_text(text)
    cfg = simulate_config(load_toml(path))
    m = hj.simulate_metrics(cfg.vehicle, cfg.controller, cfg.scenario, cfg.key())
    past = 100.0 / 5.0 * float(m.pitch_past_deg[1])
    assert past == pytest.approx(row["overshoot_pitch_pct"], rel=1e-9, abs=1e-12)


def test_a_worst_case_file_flies_the_member_exactly(small_certificate, tmp_path):
    cert = small_certificate
    row = cert.table.sort_values("cost").iloc[-1]
    text = certificate_files.case_toml(row, FLIGHT, V, hj.TDC.paper(V), 3)
    path = tmp_path / "case.toml"
    path.write_text(text)
    cfg = simulate_config(load_toml(path))
    traj = hj.simulate(cfg.vehicle, cfg.controller, cfg.scenario, cfg.key())
    m = traj.metrics
    assert bool(m.crashed) == bool(row["crashed"])
    assert float(m.roll_rms_deg[2]) == pytest.approx(row["roll_rms_deg"], rel=1e-9, abs=1e-12)
    assert float(m.pitch_rms_deg[2]) == pytest.approx(row["pitch_rms_deg"], rel=1e-9, abs=1e-12)


def _cli(*args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "hexajax.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env={"JAX_PLATFORMS": "cpu", "PATH": "", "HEXAJAX_NO_CACHE": "1"},
    )


def test_certify_command_exit_status_and_outputs(tmp_path):
    env_file = tmp_path / "env.toml"
    env_file.write_text(
        '[envelope]\nfaults = ["F1:3"]\nsensors = ["ideal"]\n'
        "onset_s = [1.0, 1.2]\ninertia_scale = [0.9, 1.1]\n"
    )
    ok = _cli(
        "certify",
        "--envelope",
        str(env_file),
        "--members",
        "6",
        "--duration",
        "3",
        "--manoeuvre",
        "hold",
        "--adversarial-starts",
        "0",
        "--out",
        "c1",
        "--no-progress",
        cwd=tmp_path,
    )
    assert ok.returncode == 0, ok.stderr
    assert "CERTIFIED" in ok.stdout
    out = tmp_path / "c1"
    doc = json.loads((out / "certificate.json").read_text())
    assert doc["certified"] and doc["members"] == 6 + 4
    assert (out / "REPORT.md").is_file() and (out / "distribution.png").is_file()
    assert len(list((out / "worst_cases").glob("*.toml"))) == 5
    # The paper's TDC gains are slow: a 5° step rises (10-90 %) in about 2 s on either axis.
    for axis in ("roll", "pitch"):
        assert 1.0 < doc["handling"][axis]["rise_s"] < 4.0, doc["handling"]
        assert 0.3 < doc["handling"][axis]["bandwidth_rad_s"] < 3.0, doc["handling"]
    assert doc["handling"]["sensor_noise"] is False  # the handling flight is quiet
    assert "## Handling qualities" in (out / "REPORT.md").read_text()
    strict = _cli(
        "certify",
        "--envelope",
        str(env_file),
        "--members",
        "6",
        "--duration",
        "3",
        "--adversarial-starts",
        "0",
        "--out",
        "c2",
        "--no-progress",
        cwd=tmp_path,
    )
    # The paper's slow gains do not follow the tuning manoeuvre's 5° steps within 5° RMS.
    assert strict.returncode == 1 and "NOT certified" in strict.stdout
    bad = _cli("certify", "--pass-rate", "2", "--out", "c3", cwd=tmp_path)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
    assert "--pass-rate" in bad.stderr and not (tmp_path / "c3").exists()
    Path(tmp_path / "bad.toml").write_text("[envelope]\nmass_scale = [0.1, 1.0]\n")
    bad = _cli("certify", "--envelope", "bad.toml", "--out", "c4", cwd=tmp_path)
    assert bad.returncode == 2 and "envelope.mass_scale" in bad.stderr


def test_adversarial_ascent_stays_inside_the_envelope_and_keeps_the_worst_point():
    from tuning import adversary

    budget = adversary.Budget(starts=4, steps=2)
    found = adversary.search(hj.TDC.paper(V), V, SMALL, FLIGHT, budget, seed=1)
    assert len(found) == 4
    for name in adversary.PARAMETERS:
        lo, hi = getattr(SMALL, name)
        assert found[name].between(lo - 1e-9, hi + 1e-9).all(), name
    assert (found["cost"] >= found["start_cost"]).all() or found["crashed"].any()
    # The ascent moved somewhere worse for at least one start (the gradient has a sign).
    assert (found["cost"] > found["start_cost"] * 1.0001).any()
    assert set(found["crash_reason"]) <= {
        "none",
        "ground",
        "tilt",
        "rate_limit",
        "speed_limit",
        "non_finite",
    }  # what a worst-case file reports


def test_default_envelope_fits_the_vehicle_and_nothing_controllable_is_not_certified(tmp_path):
    quad = envelope.read({}, 6.0, 4).envelope
    assert quad.faults == envelope.default_faults(4) and len(quad.faults) == 8
    assert envelope.read({}, 6.0, 6).envelope == envelope.DEFAULT
    doomed = envelope.Envelope(faults=("F1:1+F1:2",), sensors=("ideal",), onset_s=(1.0, 1.2))
    cert = certify.certify(hj.TDC.paper(V), V, doomed, n=2, seed=0, flight=FLIGHT, adversarial=None)
    assert not cert.certified and "no member" in cert.reasons[0]
    summary = certificate_files.write(
        cert,
        tmp_path,
        title="doomed",
        flight=FLIGHT,
        vehicle=V,
        controller=hj.TDC.paper(V),
        seed=0,
        spec="tdc",
        env=doomed,
    )
    assert summary["pass_rate"] is None
    assert json.loads((tmp_path / "certificate.json").read_text())["certified"] is False


def test_tuned_sensor_gains_are_read_checked_and_written_into_worst_cases(tmp_path):
    from hexajax import gains_file

    doc = {"controller": "tdc", "tuned": {}, "sensors": {"tuned": {"gyro_cutoff_hz": 21.5}}}
    path = tmp_path / "gains.json"
    path.write_text(json.dumps(doc))
    gains = gains_file.sensor_gains(path)
    assert gains == {"gyro_cutoff_hz": 21.5}
    for bad, message in (
        ({"gyro_cutoff_hz": 5000}, "sensors.tuned.gyro_cutoff_hz: must be"),
        ({"bogus": 1.0}, "unknown sensor gain 'bogus'"),
    ):
        path.write_text(json.dumps(dict(doc, sensors={"tuned": bad})))
        with pytest.raises(ConfigError, match=message):
            gains_file.sensor_gains(path)
    row = envelope.draw(dataclasses.replace(SMALL, sensors=("typical",)), 1, 0, 0).iloc[0]
    row = row.copy()
    row["member"], row["cost"], row["crashed"] = 0, 1.0, False
    text = certificate_files.case_toml(row, FLIGHT, V, hj.TDC.paper(V), 3, sensor_gains=gains)
    (tmp_path / "case.toml").write_text(text)
    cfg = simulate_config(load_toml(tmp_path / "case.toml"))
    assert float(cfg.scenario.sensors.gyro_cutoff_hz) == 21.5
    # The stacked scenarios of a certification fly them too.
    ens = envelope.build(
        FLIGHT,
        V,
        envelope.draw(dataclasses.replace(SMALL, sensors=("typical",)), 2, 0, 0),
        0,
        0,
        "x",
    )
    flown = gains_file.with_sensor_gains(ens.scenario, gains).sensors
    np.testing.assert_array_equal(np.asarray(flown.gyro_cutoff_hz), [21.5, 21.5])


def test_every_worst_case_file_carries_what_was_certified(small_certificate, tmp_path):
    """One writer: the envelope's and the adversary's worst cases alike name the PX4 parameter
    file, the tuned sensor gains and the gains file certified (issue 29 #3)."""
    t = small_certificate.table
    adversarial = t.head(3).assign(start_cost=t["cost"].head(3), start_crashed=False)
    cert = dataclasses.replace(small_certificate, adversarial=adversarial)
    certificate_files.write(
        cert,
        tmp_path,
        title="t",
        flight=FLIGHT,
        vehicle=V,
        controller=make("px4", vehicle=V),
        seed=3,
        spec="px4",
        env=SMALL,
        sensor_gains={"gyro_cutoff_hz": 21.5},
        gains=None,
        px4_source={"params": "/abs/p.params"},
        inputs={"/abs/p.params": "0" * 64},
    )
    files = sorted((tmp_path / "worst_cases").glob("*.toml"))
    assert any(f.name.startswith("adversarial_") for f in files)
    for f in files:
        text = f.read_text()
        assert '[px4]\nparams = "/abs/p.params"' in text, f.name
        assert "parameter file of its [px4] table" in text, f.name
    doc = json.loads((tmp_path / "certificate.json").read_text())
    assert doc["inputs"] == {"/abs/p.params": "0" * 64}


def test_certify_refuses_adversarial_gradients_that_do_not_fit(monkeypatch, capsys):
    from hexajax import memory
    from hexajax.cli import main

    monkeypatch.setattr(memory, "available", lambda: 2 * 2**30)
    code = main(
        [
            "certify",
            "--adversarial-starts",
            "4096",
            "--adversarial-steps",
            "1000",
            "--duration",
            "120",
            "--dt",
            "0.0001",
            "--out",
            "never",
        ]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    assert "--adversarial-starts: the adversarial gradients of 256 starts × 1,200,000 steps" in err


def test_a_tuned_cutoff_is_checked_against_the_flights_dt(tmp_path):
    """5 Hz flies at dt 0.05 (edge 9 Hz) although the presets' 30 Hz would not; 80 Hz at dt
    0.01 (edge 45 Hz) is refused (issue 29 #3)."""
    from hexajax import gains_file
    from hexajax.sensors import Sensors, with_values
    from hexajax.validity import check_flight

    path = tmp_path / "g.json"
    path.write_text(
        json.dumps(
            {"controller": "tdc", "tuned": {}, "sensors": {"tuned": {"gyro_cutoff_hz": 5.0}}}
        )
    )
    gains = gains_file.sensor_gains(path, dt=0.05)
    check_flight(V, 0.05, {"typical": with_values(Sensors.preset("typical"), gains)})
    with pytest.raises(ConfigError, match="at most 9 Hz"):
        check_flight(V, 0.05, {"typical": Sensors.preset("typical")})
    path.write_text(
        json.dumps(
            {"controller": "tdc", "tuned": {}, "sensors": {"tuned": {"gyro_cutoff_hz": 80.0}}}
        )
    )
    with pytest.raises(ConfigError, match="sensors.tuned.gyro_cutoff_hz: at most 45 Hz"):
        gains_file.sensor_gains(path, dt=0.01)


def test_a_false_alarm_verdict_names_where_the_false_isolations_happen():
    from tuning.certify import crashes_by_class, false_alarm_reason

    n = 40
    table = pd.DataFrame(
        {
            "fault_class": ["1×F1"] * 20 + ["1×F2"] * 20,
            "sensors": ["typical", "harsh"] * 20,
            "inertia_scale": np.linspace(0.7, 1.3, n),
            "passed": True,
            "crashed": False,
            "feasible": True,
            "cost": 1.0,
            "fdi_false_alarms": [0] * n,
            "faults": ["F1:1"] * 20 + ["F2:5:0.5"] * 20,
            "fdi_rotors": [0] * n,
        }
    )
    table.loc[[32, 34, 36, 14], "fdi_false_alarms"] = 1  # three in 1×F2, typical, high inertia
    # Rotor 2 isolated besides the half rotor 5 itself in the three 1×F2 flights; rotor 4 with
    # the dead rotor 1 once.
    table.loc[[32, 34, 36], "fdi_rotors"] = 0b010010
    table.loc[14, "fdi_rotors"] = 0b001001
    assert int(crashes_by_class(table)["false_isolations"].sum()) == 4
    reason = false_alarm_reason(table, 0.01, 6)
    assert reason.startswith("0.100 false isolations per flight > 0.01"), reason
    assert "(3 of 4 in 1×F2, typical sensing, inertia high (> 1.15); " in reason, reason
    assert reason.endswith("; rotor 2 isolated with rotor 5 faulty in 3 of 4 flights)"), reason
