"""The paper reproduction: end to end in a short version, qualitative checks on the full flight."""

import json

import numpy as np
import pytest

from hexajax.cli import main
from hexajax.reproduce import RUNS, WINDOW_NAMES, claims, fly, metrics_table

WINDOW_KEYS = {
    "name",
    "t_start",
    "t_end",
    "roll_rms_deg",
    "pitch_rms_deg",
    "roll_max_abs_deg",
    "pitch_max_abs_deg",
    "altitude_max_dev_m",
    "recovery_time_s",
}


def test_short_reproduction_end_to_end(tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["reproduce", "--duration", "12", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == set(RUNS) | {
        "vehicle",
        "sensors",
        "thrust_to_weight",
        "hover_throttle",
        "faults_acai_no_yaw",
        "faults_min_thrust_to_weight",
    }
    assert metrics["thrust_to_weight"] == pytest.approx(3.0, abs=0.01)
    assert metrics["vehicle"]["mass"] == 1.53
    for run in (metrics[name] for name in RUNS):
        assert {"crashed", "crash_time_s", "yaw_rate_final_rad_s", "windows"} <= set(run)
        assert [w["name"] for w in run["windows"]] == list(WINDOW_NAMES)
        for w in run["windows"]:
            assert WINDOW_KEYS <= set(w)
    assert metrics["tdc_wind"]["windows"][0]["t_start"] == 6.0
    report = (out / "REPORT.md").read_text()
    # the second and third faults (20 s, 30 s) never happen in 12 s: claims 3-5 are untested
    assert report.count("| held |") + report.count("| NOT held: ") == 2
    assert report.count("| not tested |") == 3
    assert "| NOT held |" not in report and "issue" not in report  # self-contained, with reasons
    assert "T/W 3.00" in report
    # a claim that fails says why, from the figures: here a (made-up) crash of the calm TDC
    crashed = dict(metrics, tdc_calm=dict(metrics["tdc_calm"], crashed=True, crash_time_s=8.0))
    first = claims(crashed, 12.0)[0]
    assert first["held"] is False and first["reason"].startswith("TDC crashed")
    figures = {p.name for p in out.glob("*.png")}
    assert figures == {
        "fig05_fault_profiles.png",
        "fig10_11_pid_calm.png",
        "fig12_13_tdc_wind.png",
        "fig14_tdc_rotor_speeds.png",
        "fig15_wind.png",
    }
    capsys.readouterr()
    assert main(["reproduce", "--duration", "12", "--out", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err


@pytest.fixture(scope="module")
def full_trajectories():
    return fly(50.0, decimation=10)


@pytest.fixture(scope="module")
def full_flight(full_trajectories):
    return metrics_table(full_trajectories)


@pytest.mark.slow
def test_full_scenario_qualitative(full_flight):
    m = full_flight
    spans = [(w["t_start"], w["t_end"]) for w in m["tdc_wind"]["windows"]]
    assert spans == [(6.0, 10.0), (10.0, 20.0), (20.0, 30.0), (30.0, 50.0)]
    # PID loses attitude after the first F1 fault (calm and windy).
    for run in ("pid_calm", "pid_wind"):
        assert m[run]["crashed"] and 10.0 < m[run]["crash_time_s"] < 20.0
        assert m[run]["windows"][1]["roll_max_abs_deg"] > 10.0
    # TDC survives the whole sequence, in calm air and in wind, and recovers from both F1 faults.
    for run in ("tdc_wind", "tdc_calm"):
        assert not m[run]["crashed"]
        for w in m[run]["windows"][1:3]:
            assert w["recovery_time_s"] is not None and w["recovery_time_s"] < 5.0
    rows = claims(m)
    assert rows[1]["held"] and len(rows) == 5


@pytest.mark.slow
@pytest.mark.parametrize("run", ["tdc_calm", "tdc_wind"])
def test_flying_through_the_heading_wrap_leaves_roll_and_pitch_alone(full_trajectories, run):
    # After the first fault the yaw is given up and the vehicle turns through ±180° (17.5 s calm,
    # 16.9 s in wind). A heading law that flips its yaw demand there kicked roll and pitch by
    # 3.4-3.6° in the second after the wrap (0.03-0.08° in the second before); the taper of
    # hexajax.control.outer leaves 0.9-1.1°.
    t = full_trajectories[run]
    yaw, times = np.asarray(t.euler[:, 2]), np.asarray(t.t)
    wrap = times[np.flatnonzero(np.abs(np.diff(yaw)) > np.pi)[0] + 1]
    error = np.abs(np.degrees(np.asarray(t.euler[:, :2]) - np.asarray(t.command[:, 1:3])))
    after = (times >= wrap) & (times <= wrap + 1.0)
    assert 10.0 < wrap < 20.0 and error[after].max() < 2.0, (wrap, error[after].max())
