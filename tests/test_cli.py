"""CLI: one-line errors (exit status 2), no overwrite without --force, loadable outputs."""

import json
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
    "controller = 'lqr'": "controller: unknown 'lqr'; allowed: tdc, pid",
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
    with pytest.raises(SystemExit) as exit_:
        main(["simulate", "--controller", "lqr"])
    assert exit_.value.code == 2 and "invalid choice" in capsys.readouterr().err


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
    assert {p.name for p in out.glob("*.png")} == {"time_history.png", "rotor_speeds.png",
                                                   "wind.png"}  # fmt: skip
    before = (out / "metrics.json").stat().st_mtime_ns
    err = _error(capsys, ["simulate", "--config", str(config), "--out", str(out)])
    assert "already exists" in err and (out / "metrics.json").stat().st_mtime_ns == before
    assert main(["simulate", "--config", str(config), "--out", str(out), "--force",
                 "--controller", "pid", "--format", "parquet"]) == 0  # fmt: skip
    assert len(pd.read_parquet(out / "trajectory.parquet")) == 1200


def test_console_script_runs_without_traceback():
    proc = subprocess.run(
        [sys.executable, "-m", "hexajax.cli", "simulate", "--duration", "0"],
        capture_output=True, text=True,
    )  # fmt: skip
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
