"""Sweeps: expansion, resume after an interrupted run, sharded = unsharded, outputs, bad configs."""

import itertools
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from distributed import free_port  # tests/ is on sys.path (pytest rootdir)
from roundoff import assert_same_to_roundoff

from hexajax.cli import main
from hexajax.errors import ConfigError
from hexajax.sweep import config, plan, results, runner, sweep
from hexajax.vehicle import VehicleParams

TINY = {
    "duration": 2.0,  # the last fault (1 s) is followed by the 1 s a verdict needs
    "fault_spacing": 0.5,
    "chunk_size": 4,
    "controllers": ["pid", "tdc"],
    "axes": {
        "faults": ["none", "F1:1", "F1:1+F1:2"],
        "onsets": [0.5],
        "turbulence": ["calm", "moderate"],
        "gust": [0.0],
        "shear": [0.0],
        "seeds": 2,
        "mass_scale": [1.0],
        "inertia_scale": [1.0],
    },
}
AXES = [
    "controller",
    "faults",
    "onset_s",
    "turbulence_w20",
    "gust_m_s",
    "shear_w20",
    "seed",
    "mass_scale",
    "inertia_scale",
    "sensors",
]


def test_expansion_is_the_full_product_without_repeats():
    cfg = config.build(
        {
            "controllers": ["pid", "tdc"],
            "axes": {
                "faults": ["none", "F1:*", "F1:*+F1:*", "F2:*:0.5"],
                "turbulence": ["calm", "light"],
                "seeds": 2,
                "mass_scale": [0.9, 1.1],
            },
        }
    )
    rows = plan.members(cfg, VehicleParams.default())
    assert len(cfg.faults) == 1 + 6 + 15 + 6
    assert len(rows) == cfg.size == 2 * 28 * 1 * 2 * 1 * 1 * 2 * 2 * 1
    assert not rows.duplicated(AXES).any()
    assert list(rows["member"]) == list(range(len(rows)))
    expected = set(itertools.product(["pid", "tdc"], cfg.faults, [0.0, 7.7167], [0, 1]))
    got = set(
        zip(rows["controller"], rows["faults"], rows["turbulence_w20"].round(4), rows["seed"])
    )
    assert got == expected
    sampled = plan.members(config.build(dict(cfg.raw, sample=100)), VehicleParams.default())
    assert len(sampled) == 100 and not sampled.duplicated(AXES).any()
    assert set(map(tuple, sampled[AXES].values)) <= set(map(tuple, rows[AXES].values))
    # controllability: rotors 1 and 2 lost together leave no hover (ACAI ≤ 0 without yaw)
    by_fault = rows.drop_duplicates("faults").set_index("faults")
    assert not by_fault.loc["F1:1+F1:2", "feasible"] and by_fault.loc["F1:1+F1:4", "feasible"]
    assert by_fault.loc["F1:1", "fault_class"] == "1×F1"
    assert by_fault.loc["F1:1+F1:4", "fault_class"] == "2×F1"


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "whole"
    cfg = config.build(TINY)
    return cfg, runner.run(cfg, out, progress=False, shard=False)


def test_resume_after_an_interrupted_run_gives_the_same_table(reference, tmp_path, capsys):
    cfg, whole = reference
    assert len(whole) == 24 and whole["member"].is_monotonic_increasing
    out = tmp_path / "split"
    assert runner.run(cfg, out, progress=False, shard=False, stop_after=2) is None
    chunks = sorted((out / runner.CHUNKS).glob("chunk-*.parquet"))
    assert len(chunks) == 2
    (out / runner.CHUNKS / ".chunk-00002.parquet.tmp").write_text("half-written")  # a kill
    with pytest.raises(ConfigError, match="already exists"):
        runner.run(cfg, out, progress=False, shard=False)
    resumed = runner.run(cfg, out, resume=True, progress=False, shard=False)
    pd.testing.assert_frame_equal(resumed, whole)
    # damaged chunks (truncated by a full disk, or another sweep's) are recomputed, never read
    first = runner.chunk_path(out, 0)
    first.write_bytes(first.read_bytes()[:100])
    runner.chunk_path(out, 3).write_bytes(runner.chunk_path(out, 1).read_bytes())
    foreign = pd.read_parquet(runner.chunk_path(out, 4))[["member"]]  # right members, no metrics
    foreign.to_parquet(runner.chunk_path(out, 4))
    capsys.readouterr()
    resumed = runner.run(cfg, out, resume=True, progress=False, shard=False)
    pd.testing.assert_frame_equal(resumed, whole)
    said = capsys.readouterr().err
    assert said.count("recomputing") == 3 and "chunk-00000" in said and "chunk-00003" in said
    # a chunk of an earlier version (no overshoot columns) is recomputed, and said so
    older = pd.read_parquet(runner.chunk_path(out, 2))
    older.drop(columns=list(results.OVERSHOOT)).to_parquet(runner.chunk_path(out, 2))
    resumed = runner.run(cfg, out, resume=True, progress=False, shard=False)
    pd.testing.assert_frame_equal(resumed, whole)
    said = capsys.readouterr().err
    assert said.count("recomputing") == 1 and "before the overshoot columns" in said
    other = config.build(dict(TINY, seed=5))
    with pytest.raises(ConfigError, match="different sweep config"):
        runner.run(other, out, resume=True, progress=False, shard=False)


def test_outcomes_make_physical_sense(reference):
    _, whole = reference
    healthy = whole[whole["faults"] == "none"]
    assert not healthy["crashed"].any()
    tdc_single = whole[(whole["controller"] == "tdc") & (whole["faults"] == "F1:1")]
    assert not tdc_single["crashed"].any()
    # PID with the paper's gains loses the vehicle after a single F1 (the paper's claim 2)...
    pid_single = whole[(whole["controller"] == "pid") & (whole["faults"] == "F1:1")]
    assert (pid_single["roll_max_abs_deg"] > tdc_single["roll_max_abs_deg"].max()).all()
    assert whole[["roll_rms_deg", "pitch_rms_deg"]].notna().all().all()


SHARDED = """
import sys
from hexajax.sweep import config, runner
import jax
assert jax.device_count() == 2, jax.devices()
cfg = config.build({tiny!r})
runner.run(cfg, sys.argv[1], progress=False, shard=True).to_parquet(sys.argv[2])
"""


def test_sharded_over_two_host_devices_equals_unsharded(reference, tmp_path):
    cfg, whole = reference
    env = dict(
        os.environ,
        XLA_FLAGS="--xla_force_host_platform_device_count=2",
        JAX_ENABLE_X64="1",
        JAX_PLATFORMS="cpu",
    )
    script = SHARDED.format(tiny=TINY)
    subprocess.run(
        [sys.executable, "-c", script, str(tmp_path / "s"), str(tmp_path / "r.pq")],
        check=True,
        env=env,
        cwd=Path(__file__).resolve().parents[1],
    )
    sharded = pd.read_parquet(tmp_path / "r.pq")
    numeric = whole.select_dtypes("number").columns
    pd.testing.assert_frame_equal(sharded.drop(columns=numeric), whole.drop(columns=numeric))
    np.testing.assert_allclose(
        sharded[numeric].to_numpy(float), whole[numeric].to_numpy(float), rtol=1e-9, atol=1e-12
    )


def test_outputs(reference, tmp_path):
    cfg, _ = reference
    out = tmp_path / "run"
    info = sweep(cfg, out, progress=False)
    # resuming a finished sweep rewrites its report with the time its flights took
    again = sweep(cfg, out, resume=True, progress=False)
    assert again["wall_s"] == pytest.approx(info["wall_s"], abs=0.5) and info["wall_s"] > 0.5
    frame = pd.read_parquet(out / "results.parquet")
    assert len(frame) == info["members"] == 24
    assert {"success", "controller_failure", "acai_no_yaw", "recovery_time_s"} <= set(frame)
    assert set(frame["crash_reason"]) <= {"none", "ground", "tilt", "rate_limit", "speed_limit"}
    assert (frame["crash_reason"] != "none").sum() == frame["crashed"].sum()
    table = pd.read_csv(out / "summary.csv")
    assert {"fault_class", "turbulence", "controller", "success_rate"} <= set(table)
    assert table["members"].sum() == 24
    for name in ("pair_heatmaps.png", "success_vs_wind.png", "REPORT.md"):
        assert (out / name).exists()
    # no single F2 fault in this sweep: no empty α figure, and the report does not embed one
    assert not (out / "error_vs_alpha.png").exists()
    assert "error_vs_alpha" not in (out / "REPORT.md").read_text()
    assert json.loads((out / "summary.json").read_text())["infeasible_members"] == 8


@pytest.mark.parametrize(
    "cfg, key",
    [
        ({"axes": {"wind_speed": [1.0]}}, "axes"),
        ({"axes": {"turbulence": []}}, "axes.turbulence"),
        ({"axes": {"faults": []}}, "axes.faults"),
        ({"axes": {"faults": ["F1:7"]}}, "axes.faults"),
        ({"axes": {"faults": ["F2:3:1.5"]}}, "axes.faults"),
        ({"axes": {"mass_scale": [0.1]}}, "axes.mass_scale"),
        ({"controllers": ["lqr"]}, "controllers"),
        ({"controllers": ["tdc:missing/gains.json"]}, "controllers"),
        ({"preset": "huge"}, "preset"),
        ({"manoeuvre": "loop"}, "manoeuvre"),
    ],
)
def test_bad_sweep_configs_are_one_line_errors(cfg, key, tmp_path, capsys):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        config.build(cfg, base_dir=tmp_path)
    path = tmp_path / "bad.toml"
    top = [f"{k} = {json.dumps(v)}" for k, v in cfg.items() if not isinstance(v, dict)]
    tables = [
        f"[{k}]\n" + "\n".join(f"{a} = {json.dumps(b)}" for a, b in v.items())
        for k, v in cfg.items()
        if isinstance(v, dict)
    ]
    path.write_text("\n".join(top + tables) + "\n")
    assert main(["sweep", "--config", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and key.split(".")[0] in err
    assert not (tmp_path / "o").exists()


def test_tuned_gains_file_is_a_controller(reference, tmp_path):
    """`tdc:FILE` flies the gains of a gains.json (relative to the config's folder)."""
    import dataclasses

    from hexajax.control import TDCGains
    from hexajax.gains_file import gains_table

    fast = dataclasses.replace(TDCGains.paper(), omega_n=np.array([6.0, 6.0]))
    (tmp_path / "gains.json").write_text(json.dumps({"tuned": gains_table(fast)}))
    cfg = config.build(dict(TINY, controllers=["tdc", "tdc:gains.json"]), base_dir=tmp_path)
    assert [c.name for c in cfg.controllers] == ["tdc", f"tdc-{tmp_path.name}"]
    frame = runner.run(cfg, tmp_path / "out", progress=False, shard=False)
    paper = frame[frame["controller"] == "tdc"].reset_index(drop=True)
    tuned = frame[frame["controller"] != "tdc"].reset_index(drop=True)
    _, whole = reference
    ref_tdc = whole[whole["controller"] == "tdc"].reset_index(drop=True)
    np.testing.assert_allclose(paper["roll_rms_deg"], ref_tdc["roll_rms_deg"], rtol=1e-12)
    assert not np.allclose(tuned["pitch_rms_deg"], paper["pitch_rms_deg"])


def _processes(out, resume=False):
    """Two processes of one sweep (jax.distributed on localhost, gloo CPU collectives)."""
    root = Path(__file__).resolve().parents[1]
    env = dict(
        os.environ, JAX_PLATFORMS="cpu", XLA_FLAGS="--xla_force_host_platform_device_count=1"
    )
    port, extra = free_port(), ["--resume"] if resume else []
    argv = [sys.executable, str(root / "tests" / "multiprocess_sweep.py"), "2"]
    return [
        subprocess.Popen(
            [*argv, str(i), str(port), str(out), json.dumps(TINY), *extra],
            env=env,
            cwd=root,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(2)
    ]


def test_two_processes_equal_one_and_resume_after_one_is_killed(reference, tmp_path):
    import time

    cfg, whole = reference
    out = tmp_path / "mp"
    procs = _processes(out)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and not list((out / runner.CHUNKS).glob("chunk-*")):
        assert all(p.poll() is None for p in procs), [p.communicate() for p in procs]
        time.sleep(0.2)
    procs[1].kill()  # one host dies; the other is left waiting for its peer
    try:
        procs[0].wait(timeout=30)
    except subprocess.TimeoutExpired:
        procs[0].kill()
    for p in procs:
        p.communicate()
    written = len(list((out / runner.CHUNKS).glob("chunk-*.parquet")))
    assert 1 <= written < 6
    procs = _processes(out, resume=True)
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err[-2000:]
    table = pd.read_parquet(out.with_suffix(".parquet"))
    numeric = whole.select_dtypes("number").columns
    pd.testing.assert_frame_equal(table.drop(columns=numeric), whole.drop(columns=numeric))
    np.testing.assert_allclose(
        table[numeric].to_numpy(float), whole[numeric].to_numpy(float), rtol=1e-9, atol=1e-12
    )


def test_cli_resume_uses_the_sweeps_own_config(reference, tmp_path, capsys):
    """`hexajax sweep --out DIR --resume` (the command the interrupt message prints) continues
    with the config the sweep was started with; naming another one is refused before running."""
    cfg, whole = reference
    out = tmp_path / "cli"
    assert runner.run(cfg, out, progress=False, shard=False, stop_after=1) is None
    (tmp_path / "other.toml").write_text("seed = 3\n")
    assert (
        main(["sweep", "--out", str(out), "--resume", "--config", str(tmp_path / "other.toml")])
        == 2
    )
    assert "drop --config" in capsys.readouterr().err
    assert main(["sweep", "--out", str(out), "--resume", "--no-progress"]) == 0
    table = pd.read_parquet(out / "results.parquet")
    assert len(table) == len(whole) and list(table["member"]) == list(whole["member"])


def test_a_steps_sweep_reports_the_fault_free_overshoot_its_flights_show(tmp_path):
    """manoeuvre = "steps": each member's overshoot past the +5° tilt steps before its fault is a
    column, the summary's median and a REPORT table, and it is what the member's recorded flight
    shows; with "hold" (no step to overshoot) the columns are NaN, not a perfect 0 %."""
    from hexajax.control import make
    from hexajax.rollout import simulate

    raw = dict(
        TINY,
        duration=3.0,  # the pitch reversal at 1.65 s: an onset of 1.5 s reads both steps
        manoeuvre="steps",
        controllers=["tdc"],
        axes=dict(TINY["axes"], faults=["F1:1"], onsets=[1.5, 1.0], turbulence=["calm"], seeds=1),
    )
    cfg = config.build(raw)
    out = tmp_path / "steps"
    sweep(cfg, out, progress=False)
    frame = pd.read_parquet(out / "results.parquet")
    # before the roll step has peaked (onset 1 s): not read, rather than 0 %
    assert frame[frame["onset_s"] == 1.0]["pre_fault_roll_overshoot_pct"].isna().all()
    frame = frame[frame["onset_s"] == 1.5]
    row = frame.iloc[0]
    vehicle = VehicleParams.default()
    scenario, key = plan.scenario_of(
        cfg, vehicle, frame.iloc[[0]][list(plan.members(cfg, vehicle).columns)]
    )
    traj = simulate(vehicle, make("tdc", vehicle=vehicle), scenario, key)
    t, euler, command = (np.asarray(x) for x in (traj.t, traj.euler, traj.command))
    before = t < row["onset_s"]
    for axis, (k, c) in {"roll": (0, 1), "pitch": (1, 2)}.items():
        past = (euler[before, k] - command[before, c]) * np.sign(command[before, c])
        expected = 100.0 * np.degrees(max(past.max(), 0.0)) / 5.0
        assert row[f"pre_fault_{axis}_overshoot_pct"] == pytest.approx(expected, rel=0.02, abs=0.05)
    table = pd.read_csv(out / "summary.csv").set_index("onset_s")
    assert table.loc[1.5, "median_roll_overshoot_pct"] == pytest.approx(
        row["pre_fault_roll_overshoot_pct"]
    )
    assert np.isnan(table.loc[1.0, "median_roll_overshoot_pct"])
    assert "| tdc | " in (out / "REPORT.md").read_text().split("Fault-free handling")[1]
    held = config.build(dict(raw, manoeuvre="hold"))
    sweep(held, tmp_path / "hold", progress=False)
    frame = pd.read_parquet(tmp_path / "hold" / "results.parquet")
    assert frame["pre_fault_roll_overshoot_pct"].isna().all()
    assert "median_roll_overshoot_pct" not in pd.read_csv(tmp_path / "hold" / "summary.csv")
    assert "Fault-free handling" not in (tmp_path / "hold" / "REPORT.md").read_text()


def test_sensors_axis_splits_the_summary_and_ideal_rows_equal_the_plain_sweep(reference, tmp_path):
    """A sensors axis flies every member through the sensor model (one compile); its ideal rows
    are the plain sweep's (to round-off: two programs), and the report and summary tell the
    presets apart."""
    _, whole = reference
    cfg = config.build(
        dict(TINY, controllers=["tdc"], axes=dict(TINY["axes"], sensors=["ideal", "typical"]))
    )
    out = tmp_path / "run"
    info = sweep(cfg, out, progress=False)
    frame = pd.read_parquet(out / "results.parquet")
    assert len(frame) == 24 and set(frame["sensors"]) == {"ideal", "typical"}
    ideal = frame[frame["sensors"] == "ideal"].reset_index(drop=True)
    plain = whole[whole["controller"] == "tdc"].reset_index(drop=True)
    for column in ("roll_rms_deg", "pitch_rms_deg", "motor_activity", "crashed"):
        # Two programs (with and without the sensor model): equal to round-off.
        assert_same_to_roundoff(ideal[column].to_numpy(), plain[column].to_numpy(), column)
    assert (ideal["estimate_error_deg"] == 0).all()
    typical = frame[frame["sensors"] == "typical"]
    assert (typical["estimate_error_deg"] > 0).all()
    assert set(info["by_controller"]) == {"tdc (ideal)", "tdc (typical)"}
    table = pd.read_csv(out / "summary.csv")
    assert {"sensors", "median_motor_activity"} <= set(table)
    assert "tdc (typical)" in (out / "REPORT.md").read_text()


def test_figures_and_fdi_table_split_by_every_varied_axis():
    """Sensors and turbulence both vary: a heatmap row and an FDI table row per combination,
    an α figure only with single F2 faults (a made-up frame: no flights needed)."""
    from hexajax.sweep import figures, results

    rows = []
    for sensors, w20, ok in (
        ("ideal", 0.0, True),
        ("harsh", 0.0, False),
        ("ideal", 7.7167, True),
        ("harsh", 7.7167, False),
    ):
        for member, (fc, a, b) in enumerate((("1×F1", 1, 0), ("2×F1", 1, 2))):
            rows.append(
                dict(
                    member=member,
                    controller="tdc+fdi+hold",
                    sensors=sensors,
                    turbulence_w20=w20,
                    fault_class=fc,
                    rotor_a=a,
                    rotor_b=b,
                    feasible=True,
                    success=ok,
                    fdi_delay_s=0.2,
                    fdi_false_alarms=0,
                    fdi_missed=0,
                    roll_rms_deg=1.0,
                    pitch_rms_deg=1.0,
                )
            )
    frame = pd.DataFrame(rows).assign(
        turbulence=lambda f: f["turbulence_w20"].map(results._turbulence_name)
    )
    assert figures.varied(frame) == ["sensors", "turbulence"]
    fig = figures.pair_heatmaps(frame, 6)
    assert len([ax for ax in fig.axes if ax.images]) == 4  # not one pooled 0.50 panel
    assert figures.error_vs_alpha(frame) is None
    table = results.fdi_table(frame)
    assert len(table) == 8 and {"sensors", "turbulence"} <= set(table)


def test_dodge_stays_within_the_x_spacing_and_one_value_is_categorical():
    """Eight lines over α = 0.25, 0.5, 0.75 spread over 0.3 of the 0.25 spacing (never near
    another α); one α only: a categorical slot, not a fake α range."""
    from hexajax.sweep import figures

    step, categorical = figures.dodge([0.25, 0.5, 0.75, 0.5], 8)
    assert not categorical and 7 * step == pytest.approx(0.3 * 0.25)
    step, categorical = figures.dodge([0.5, 0.5], 8)
    assert categorical and 7 * step == pytest.approx(0.6)
    assert figures.dodge([0.5, 1.0], 1) == (0.0, False)
    assert [figures.fault_group(c) for c in ("none", "1×F2", "2×F1", "1×F1+1×F2")] == [
        "no fault",
        "single fault",
        "double fault",
        "double fault",
    ]


def test_report_and_summary_split_every_varied_axis():
    """Onsets vary: the summary and the report's fault-class table keep them apart."""
    import types

    from hexajax.sweep import results

    rows = [
        dict(
            member=k,
            controller="tdc",
            sensors="ideal",
            turbulence_w20=0.0,
            onset_s=onset,
            fault_class="1×F1",
            feasible=True,
            crashed=False,
            roll_rms_deg=rms,
            pitch_rms_deg=1.0,
            motor_activity=0.0,
        )
        for k, (onset, rms) in enumerate(((1.0, 1.0), (2.0, 9.0)))
    ]
    frame = results.add_success(pd.DataFrame(rows), 5.0)
    table = results.summary(frame)
    assert list(table["success_rate"]) == [1.0, 0.0] and "onset_s" in table
    cfg = types.SimpleNamespace(
        preset="t",
        duration=5.0,
        faults=[1],
        success_rms_deg=5.0,
        controllers=[types.SimpleNamespace(name="tdc")],
        manoeuvre="hold",
    )
    info = dict(
        members=2,
        wall_s=1.0,
        peak_rss_mb=1,
        crashes=0,
        controller_failures=0,
        infeasible_crashes=0,
        infeasible_members=0,
    )
    report = results._report(cfg, frame, table, info)
    assert "| 1×F1 | tdc | onset 1 s | 1 | 1.000 |" in report
    assert "| 1×F1 | tdc | onset 2 s | 1 | 0.000 |" in report
