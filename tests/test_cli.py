"""CLI: one-line errors (exit status 2), no overwrite without --force, loadable outputs."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from hexajax.cli import main
from hexajax.config import ConfigError, build, load

ROOT = Path(__file__).resolve().parents[1]


def _error(capsys, argv):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    return err


BAD = {
    "bogus = 1": "unknown key 'bogus'",
    "[wind]\nshear = 3": "wind: unknown key 'shear'",
    "[[faults]]\nmotor = 7\nonset = 1": "faults[0].motor: must be an integer 1..6",
    "[[faults]]\nmotor = 2\nalpha = 1.5": "faults[0].alpha: must be >= 0.0 and <= 1.0",
    "[[faults]]\nmotor = 2\nonset = 99": "faults[0].onset",
    "dt = 0.5": "dt: must be >= 0.0001 and <= 0.05",
    "[tdc]\nomega_n = [-1.0, 1.0]": "tdc.omega_n: must be >= 1e-06 and <= 300.0, got -1.0",
    "[tdc]\nzeta = 0.9": "tdc.zeta: expected a list of 2 numbers",
    "controller = 'lqr'": "controller: unknown controller 'lqr'; allowed: tdc | indi | pid | px4, "
    "each with optional +wls +fdi +hold",
    "controller = 'tdc+fdi+fdi'": "controller: feature 'fdi' given twice in 'tdc+fdi+fdi'",
    "[wind]\nturbulence = 'hurricane'": "wind.turbulence: unknown 'hurricane'",
    "[vehicle]\nmass = -1": "vehicle.mass: must be >= 0.0153",
    "[commands]\ntimes = [1.0, 2.0]": "commands.times: must start at 0",
    "duration = 'long'": "duration: expected a number",
}


@pytest.mark.parametrize("text, message", list(BAD.items()))
def test_bad_config_is_rejected_with_one_line(tmp_path, capsys, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text + "\n")
    err = _error(capsys, ["simulate", "--config", str(path), "--out", str(tmp_path / "o")])
    assert message in err
    assert not (tmp_path / "o").exists()


def test_bad_files_and_options(tmp_path, capsys):
    assert "file not found" in _error(capsys, ["simulate", "--config", str(tmp_path / "x.toml")])
    broken = tmp_path / "broken.toml"
    broken.write_text("a = [\n")
    assert "not valid TOML" in _error(capsys, ["simulate", "--config", str(broken)])
    assert "unknown controller 'lqr'" in _error(capsys, ["simulate", "--controller", "lqr"])
    assert "unknown feature 'hover'" in _error(capsys, ["simulate", "--controller", "pid+hover"])


def test_example_config_equals_the_built_in_default():
    example = build(load(ROOT / "examples" / "paper.toml"))
    default = build({})
    assert example.scenario.duration == default.scenario.duration
    for a, b in zip(
        (example.scenario.faults, example.scenario.wind, example.scenario.commands),
        (default.scenario.faults, default.scenario.wind, default.scenario.commands),
    ):
        for field in a.__dataclass_fields__:
            np.testing.assert_allclose(getattr(a, field), getattr(b, field), err_msg=field)
    with pytest.raises(ConfigError, match="windows"):
        build({"windows": [5.0, 4.0]})


def test_simulate_writes_outputs_and_refuses_to_overwrite(tmp_path, capsys):
    config = tmp_path / "short.toml"
    config.write_text(
        'duration = 12.0\nwindows = [6.0, 10.0, 12.0]\n[wind]\nturbulence = "light"\n'
    )
    out = tmp_path / "run"
    assert main(["simulate", "--config", str(config), "--out", str(out)]) == 0
    assert "no crash" in capsys.readouterr().out
    frame = pd.read_csv(out / "trajectory.csv")
    assert len(frame) == 1200 and {"t_s", "roll_deg", "rotor3_rad_s", "wind_x_m_s"} <= set(frame)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["crashed"] is False and len(metrics["windows"]) == 2
    assert {p.name for p in out.glob("*.png")} == {
        "time_history.png",
        "rotor_speeds.png",
        "wind.png",
    }
    before = (out / "metrics.json").stat().st_mtime_ns
    err = _error(capsys, ["simulate", "--config", str(config), "--out", str(out)])
    assert "already exists" in err and (out / "metrics.json").stat().st_mtime_ns == before
    assert (
        main(
            [
                "simulate",
                "--config",
                str(config),
                "--out",
                str(out),
                "--force",
                "--controller",
                "pid",
                "--format",
                "parquet",
            ]
        )
        == 0
    )
    assert len(pd.read_parquet(out / "trajectory.parquet")) == 1200


def test_console_script_runs_without_traceback():
    proc = subprocess.run(
        [sys.executable, "-m", "hexajax.cli", "simulate", "--duration", "0"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "duration: must be > 0.0" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_console_script_exposes_one_cpu_device_per_core(monkeypatch):
    from hexajax import cli

    monkeypatch.setattr(cli.os, "sched_getaffinity", lambda pid: {0, 1, 2}, raising=False)
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_enable_fast_math=false")
    cli._one_cpu_device_per_core()
    assert cli.os.environ["XLA_FLAGS"] == (
        "--xla_cpu_enable_fast_math=false --xla_force_host_platform_device_count=3"
    )
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=1")
    cli._one_cpu_device_per_core()  # the user's count wins
    assert cli.os.environ["XLA_FLAGS"] == "--xla_force_host_platform_device_count=1"


def test_console_script_turns_on_multi_output_fusion_beside_the_users_options(monkeypatch):
    from hexajax import cli

    fusion = "--xla_backend_extra_options=xla_cpu_use_multi_output_fusion"
    monkeypatch.delenv(cli.FUSION_ENV, raising=False)
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_enable_fast_math=false")
    cli.cpu_multi_output_fusion()
    assert cli.os.environ["XLA_FLAGS"] == f"--xla_cpu_enable_fast_math=false {fusion}"
    cli.cpu_multi_output_fusion()  # once only
    assert cli.os.environ["XLA_FLAGS"] == f"--xla_cpu_enable_fast_math=false {fusion}"
    monkeypatch.setenv("XLA_FLAGS", "--xla_backend_extra_options=mine=1 --xla_dump_to=d")
    cli.cpu_multi_output_fusion()  # the user's backend options are kept
    assert cli.os.environ["XLA_FLAGS"] == (
        "--xla_dump_to=d --xla_backend_extra_options=mine=1,xla_cpu_use_multi_output_fusion"
    )
    monkeypatch.setenv("XLA_FLAGS", "")
    monkeypatch.setenv(cli.FUSION_ENV, "0")
    cli.cpu_multi_output_fusion()
    assert cli.os.environ["XLA_FLAGS"] == ""
    monkeypatch.delenv(cli.FUSION_ENV)
    cli.cpu_multi_output_fusion(px4=True)  # not for PX4's controller (its docstring says why)
    assert cli.os.environ["XLA_FLAGS"] == ""
    monkeypatch.setenv(cli.FUSION_ENV, "1")  # unless asked for
    cli.cpu_multi_output_fusion(px4=True)
    assert cli.os.environ["XLA_FLAGS"] == fusion


def test_console_script_sets_xlas_options_before_flying(monkeypatch):
    from hexajax import cli

    called = []
    monkeypatch.setattr(cli, "xla_options", lambda px4=False: called.append(px4))
    monkeypatch.setattr(cli.sys, "argv", ["hexajax", "acai"])
    assert cli.entry() == 0 and called == [False]


def test_which_command_lines_fly_px4s_controller(tmp_path):
    from hexajax import cli

    def flies(*argv):
        return cli.flies_px4(cli.parser().parse_args(list(argv)))

    files = {
        "px4.toml": 'controller = "px4+fdi"\n',
        "typhoon.toml": '[px4]\nairframe = "typhoon_h480"\n',
        "sweep.toml": 'controllers = ["tdc", "px4:gains.json"]\n',
        "tdc.toml": 'controller = "tdc"\n[vehicle]\nmass = 2.0\n',
        "broken.toml": "controller = \n",
        "odd.toml": "controllers = 5\ncontroller = 3\n",
        "px4.json": '{"spec": "px4"}',
        "older.json": '{"controller": "px4", "tuned": {}}',
        "tdc.json": '{"spec": "tdc"}',
        "list.json": "[1, 2]",
    }
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    path = {name: str(tmp_path / name) for name in files}
    tuned, swept = tmp_path / "run", tmp_path / "swept"
    tuned.mkdir()
    swept.mkdir()
    (tuned / "config.json").write_text('{"controller": "px4"}')
    (swept / "sweep.json").write_text('{"config": {"raw": {"controllers": ["px4"]}}}')
    assert flies("tune", "--controller", "px4")
    assert flies("certify", "--params", "current.params")
    assert flies("tune", "--config", path["px4.toml"])
    assert flies("tune", "--config", path["typhoon.toml"])
    assert flies("sweep", "--config", path["sweep.toml"])
    assert flies("simulate", "--gains", path["px4.json"])
    assert flies("certify", "--gains", path["older.json"])  # "controller" names it, no "spec"
    assert flies("tune", "--resume", "--out", str(tuned))
    assert flies("sweep", "--resume", "--out", str(swept))  # a sweep keeps it in sweep.json
    assert not flies("tune", "--controller", "indi", "--sensors", "typical")
    assert not flies("tune", "--config", path["px4.toml"], "--controller", "tdc")  # it overrides
    assert not flies("tune", "--config", path["tdc.toml"])
    assert not flies("simulate", "--gains", path["tdc.json"])
    # unreadable, odd or missing files are the command's to report, later, in one line
    for name in ("broken.toml", "odd.toml"):
        assert not flies("sweep", "--config", path[name])
    assert not flies("certify", "--gains", path["list.json"])
    assert not flies("tune", "--config", str(tmp_path / "missing.toml"))
    assert not flies("tune", "--resume", "--out", str(tmp_path / "nowhere"))


HEAVY = "[vehicle]\nmass = 2.2\ninertia = [0.05, 0.066, 0.14]\n"


def test_one_vehicle_table_for_every_command(tmp_path, capsys):
    """A file holding only [vehicle] is a valid config of every command, and each uses it."""
    from hexajax.sweep import config as sweep_config
    from tuning import config as tune_config

    path = tmp_path / "heavy.toml"
    path.write_text(HEAVY)
    raw = load(path)
    assert build(raw).vehicle.mass == 2.2
    tuned = tune_config.build(raw)
    assert tuned.vehicle.mass == 2.2 and tuned.raw["vehicle"]["mass"] == 2.2  # resumable
    assert tune_config.build(tuned.raw).vehicle.mass == 2.2
    assert sweep_config.build(raw).vehicle.mass == 2.2
    # acai: the file's vehicle, the same as naming its mass on the command line
    results = []
    for extra in ([], ["--config", str(path)], ["--mass", "2.2"]):
        assert main(["acai", "--json", "--no-yaw", "--health", "1,1,0,1,1,1", *extra]) == 0
        results.append(json.loads(capsys.readouterr().out)["acai"])
    assert results[1] == pytest.approx(results[2]) and results[1] != pytest.approx(results[0])
    # reproduce and acai take a file that holds the vehicle and nothing else
    path.write_text("duration = 5.0\n" + HEAVY)
    for command in ("reproduce", "acai"):
        assert (
            main(
                [command, "--config", str(path), "--out", str(tmp_path / "o")][
                    : 3 if command == "acai" else 5
                ]
            )
            == 2
        )
        assert "unknown key 'duration'; allowed: vehicle" in capsys.readouterr().err


def test_custom_layout_round_trips_through_its_table():
    from hexajax.config import read_vehicle, vehicle_differences, vehicle_table

    octo = read_vehicle(
        {
            "vehicle": {
                "arm_angles_deg": [0, 45, 90, 135, 180, 225, 270, 315],
                "spin_signs": [1, -1] * 4,
                "mass": 2.5,
            }
        }
    )
    assert octo.n_rotors == 8
    again = read_vehicle({"vehicle": vehicle_table(octo)})
    assert vehicle_differences(vehicle_table(octo), vehicle_table(again)) == []
    assert vehicle_differences(vehicle_table(octo), {**vehicle_table(again), "mass": 2.0}) == [
        "mass"
    ]
    with pytest.raises(ConfigError, match="vehicle.spin_signs"):
        read_vehicle({"vehicle": {"arm_angles_deg": [0, 90, 180, 270], "spin_signs": [1, 0, 1, 1]}})


@pytest.mark.parametrize("duration", [10.0, 20.0, 30.0])
def test_default_windows_for_any_duration(duration):
    """The paper's window edges (6, 10, 20, 30 s) that lie inside the flight, then its end."""
    edges = build({}, duration=duration).scenario.window_edges
    assert list(edges) == [e for e in (6.0, 10.0, 20.0, 30.0) if e < duration] + [duration]


def test_windows_after_a_crash_are_null_not_perfect():
    from hexajax.io import metrics_dict
    from hexajax.metrics import WINDOWED, Metrics

    ones = np.ones(4)
    m = Metrics(
        t_start=np.array([0.0, 0.0, 5.0, 10.0]),
        t_end=np.array([20.0, 5.0, 10.0, 20.0]),
        **{f: 0.0 * ones for f in WINDOWED},
        crashed=np.array(True),
        crash_time_s=np.array(7.0),
        yaw_rate_final_rad_s=np.array(0.0),
        crash_reason=np.array(2),
    )
    d = metrics_dict(m)
    assert d["crash_reason"] == "tilt"
    assert [w["status"] for w in d["windows"]] == ["flown", "crashed", "after_crash"]
    assert d["windows"][2]["roll_rms_deg"] is None and d["windows"][1]["roll_rms_deg"] == 0.0


def test_toml_faults_split_the_windows_like_scenario_hover():
    from hexajax.scenario import default_windows

    cfg = build(
        {
            "duration": 8.0,
            "commands": {"times": [0.0]},
            "faults": [{"motor": 1, "onset": 4.0}, {"motor": 2, "onset": 2.0}],
        }
    )
    assert list(cfg.scenario.window_edges) == [0.0, 2.0, 4.0, 8.0]
    np.testing.assert_array_equal(
        cfg.scenario.window_edges, default_windows(cfg.scenario.faults, 8.0)
    )


def test_version(capsys):
    from hexajax import __version__

    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out.strip() == f"hexajax {__version__}"


@pytest.mark.parametrize("argv", [["--version"], ["--help"], ["tune", "--help"]])
def test_version_and_help_do_not_load_jax(argv):
    """They answer in a fraction of a second: jax alone takes seconds to import."""
    code = (
        "import sys; from hexajax.cli import entry; sys.argv = ['hexajax', *sys.argv[1:]]\n"
        "try:\n    entry()\nexcept SystemExit:\n    print('jax' in sys.modules)"
    )
    proc = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stdout.splitlines()[-1] == "False", proc.stderr


def test_console_script_keeps_xla_log_lines_away(tmp_path):
    """XLA's C++ LOG(ERROR) lines (its slow-compile alarm among them) do not reach the user of
    the console script; a dump directory XLA cannot create makes it log one on any compile."""
    code = (
        "import sys; from hexajax import cli\n"
        "if sys.argv[1] == 'quiet': cli._quiet_xla_logs()\n"
        "import jax; print(jax.jit(lambda x: x + 1)(1.0))"
    )
    env = {k: v for k, v in os.environ.items() if k != "TF_CPP_MIN_LOG_LEVEL"}
    env.update(JAX_PLATFORMS="cpu", XLA_FLAGS=f"--xla_dump_to={tmp_path / 'file' / 'dump'}")
    (tmp_path / "file").write_text("not a directory")

    def stderr(mode):
        proc = subprocess.run(
            [sys.executable, "-c", code, mode], capture_output=True, text=True, env=env
        )
        assert proc.returncode == 0 and proc.stdout.strip() == "2.0", proc.stderr
        return proc.stderr

    assert "dump" in stderr("loud")  # the check can fail: XLA does log here
    assert stderr("quiet") == ""


@pytest.mark.parametrize("when", ["writing", "evaluating"])
def test_interrupt_during_the_final_evaluation_says_the_search_is_complete(
    tmp_path, capsys, monkeypatch, when
):
    """Ctrl-C after the search, while the report is written: the checkpoint is complete and
    the message says so (not "nothing was written"). ``evaluating``: the signal arrives while
    the gains are evaluated (the handler defers it): the job stops there, before certifying
    and writing, with status 130 — not an exit 0 that dropped it."""
    import signal

    from tuning import checkpoint, report, run

    def finished_search(problem, out, resume=False, progress=True, announce=None, **_):
        state = {"selected_z": np.zeros(6)}
        meta = dict(
            step=1,
            rollouts=1,
            wall_s=0.0,
            best_val=1.0,
            history=[],
            fingerprint="",
            method="adam",
        )
        checkpoint.save(Path(out) / run.CHECKPOINT_DIR, state, meta)
        return state, meta

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    sent = []

    def signalled(problem, z):  # the start's evaluation and the tuned gains': one Ctrl-C
        if not sent:
            sent.append(os.kill(os.getpid(), signal.SIGINT))

    def never(*args, **kwargs):
        raise AssertionError("certified after a Ctrl-C")

    monkeypatch.setattr(run, "search", finished_search)
    if when == "writing":
        monkeypatch.setattr(report, "write_outputs", interrupted)
    else:
        monkeypatch.setattr(report, "evaluate", signalled)
        monkeypatch.setattr(report, "certify_result", never)
    assert main(["tune", "--out", str(tmp_path / "run"), "--no-progress"]) == 130
    err = capsys.readouterr().err
    assert "the search is complete; checkpoint saved" in err and "--resume" in err
    assert not (tmp_path / "run" / "summary.json").exists()
