"""hexajax identify: the log readers on the real logs of ../shared/flightlogs, their one-line
refusals, and the whole command on real Crazyflie flights against the anchors' equation error."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
import tomllib

from hexajax import logs, schema
from hexajax.errors import ConfigError
from hexajax.logs import LogError

ROOT = Path(__file__).resolve().parents[1]
LOGS = ROOT.parent / "shared" / "flightlogs"
needs_logs = pytest.mark.skipif(not LOGS.is_dir(), reason="../shared/flightlogs is not here")
CRAZYFLIE = LOGS / "crazyflie"


@needs_logs
def test_crazyflie_reader_units_and_rate():
    s = logs.read(CRAZYFLIE / "log10")
    assert s.command.values.shape[1] == 4
    assert 990 < s.gyro.rate_hz < 1030  # ≈ 1 kHz, as the log's README says
    at_rest = s.accel.values[s.accel.t < s.accel.t[0] + 2.0]
    np.testing.assert_allclose(np.linalg.norm(at_rest.mean(0)), 9.81, rtol=0.01)  # g → m/s²
    assert s.command.values.min() >= 0.0 and s.command.values.max() <= 1.0
    (segment,) = logs.segments(s, (35.0, 65.0))  # one flight, thrust drops included
    assert segment.duration > 29.0


@needs_logs
def test_a_damaged_crazyflie_log_is_one_line(tmp_path):
    data = (CRAZYFLIE / "log15").read_bytes()
    cut = tmp_path / "cut"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(LogError, match="CRC-32 does not match"):
        logs.read(cut)
    flipped = bytearray(data)
    flipped[5000] ^= 0xFF
    (tmp_path / "flipped").write_bytes(bytes(flipped))
    with pytest.raises(LogError, match="CRC-32"):
        logs.read(tmp_path / "flipped")


@needs_logs
def test_px4_ulogs_are_read_and_refused_for_what_they_lack():
    real = logs.read(LOGS / "px4" / "real_fmuv5_quad_short.ulg")
    assert real.command.rate_hz == pytest.approx(10.0, rel=0.05)  # actuator_outputs at 10 Hz
    assert real.gyro.rate_hz > 150.0
    with pytest.raises(LogError, match="no airborne segment"):
        logs.segments(real)
    sitl = logs.read(LOGS / "px4" / "sitl_quad_events.ulg")
    assert sitl.rpm is not None and sitl.positions.shape == (4, 2)
    # CA_ROTOR0 at PX 0.1515, PY 0.245 (FRD) is at y = -0.245 in hexajax's FLU; KM > 0 is
    # counter-clockwise: spin sign -1
    np.testing.assert_allclose(sitl.positions[0], [0.1515, -0.245], atol=1e-6)
    assert sitl.spin_signs[0] == -1.0


@needs_logs
def test_gazebo_csv_is_read_in_hexajax_frame():
    s = logs.read(LOGS / "gazebo_quadrotor" / "quadrotor_model.csv")
    assert s.command.rate_hz == pytest.approx(100.0, rel=0.01)
    assert np.median(s.accel.values[:, 2]) == pytest.approx(9.8, abs=0.3)  # FRD -9.8 → FLU up


CSV_HEADER = "t,u1,u2,u3,u4,gyro_x,gyro_y,gyro_z,acc_x,acc_y,acc_z\n"


def _csv(tmp_path, rows: str, header: str = CSV_HEADER) -> Path:
    path = tmp_path / "log.csv"
    path.write_text(header + rows)
    return path


@pytest.mark.parametrize(
    "header, rows, message",
    [
        (
            CSV_HEADER,
            "0,0.5,0.5,0.5,0.5,0,0,0,0,0,9.8\n0,0.5,0.5,0.5,0.5,0,0,0,0,0,9.8\n",
            "timestamps go backwards or repeat at sample 1",
        ),
        ("t,u1,gyro_x,gyro_y,gyro_z\n", "0,0.5,0,0,0\n0.1,0.5,0,0,0\n", "missing column"),
        ("t,gyro_x\n", "0,1\n", "no rotor command columns"),
        (CSV_HEADER, "0,0.5,0.5,0.5,0.5,0,0,0,0,0,9.8\n", "fewer than 2 samples"),
    ],
)
def test_bad_csv_logs_are_one_line(tmp_path, header, rows, message):
    with pytest.raises(LogError, match=message):
        logs.segments(logs.read(_csv(tmp_path, rows, header)))


def test_a_log_too_short_or_never_airborne_is_refused(tmp_path):
    t = np.arange(0, 1.0, 0.01)
    rows = "".join(f"{x},0.5,0.5,0.5,0.5,0,0,0,0,0,9.8\n" for x in t)
    with pytest.raises(LogError, match="at least 1.6 s of flight"):
        logs.segments(logs.read(_csv(tmp_path, rows)))
    t = np.arange(0, 10.0, 0.01)
    rows = "".join(f"{x},0.0,0.0,0.0,0.0,0,0,0,0,0,9.8\n" for x in t)
    with pytest.raises(LogError, match="no airborne segment"):
        logs.segments(logs.read(_csv(tmp_path, rows)))


def test_a_binary_file_that_is_no_log_is_refused(tmp_path):
    path = tmp_path / "x.bin"
    path.write_bytes(b"\x00\x01\x02" * 10)
    with pytest.raises(LogError, match="not a flight log hexajax reads"):
        logs.read(path)
    with pytest.raises(ConfigError, match="file not found"):
        logs.read(tmp_path / "missing.ulg")


def test_the_identify_table_is_read_by_its_declarations():
    from hexajax.identify.run import Options

    assert schema.read({}, Options, "identify.") == Options()
    assert schema.read({"hold": ["inertia_zz"]}, Options, "identify.").hold == ("inertia_zz",)
    with pytest.raises(ConfigError, match=r"identify.k_sigma: must be >= 0.5 and <= 10.0"):
        schema.read({"k_sigma": 0.1}, Options, "identify.")
    with pytest.raises(ConfigError, match=r"identify.hold: unknown 'mass'; allowed: thrust_coeff"):
        schema.read({"hold": ["mass"]}, Options, "identify.")
    with pytest.raises(ConfigError, match="identify: unknown key 'kappa'"):
        schema.read({"kappa": 1}, Options, "identify.")


def test_toml_writer_reads_back():
    from hexajax import tomlfile

    tables = {
        "vehicle": {
            "mass": 0.027,
            "inertia": [1e-5, 2e-5, 3e-5],
            "spin_signs": [1, -1],
            "drag": False,
            "name": 'a "b"',
        }
    }
    assert tomllib.loads(tomlfile.dumps(tables, "header\nline")) == tables


@needs_logs
def test_identify_crazyflie_end_to_end(tmp_path, capsys):
    """The command on two real Crazyflie flights: every file written, vehicle.toml flies, and
    the output-error fit predicts every held-out channel (angular acceleration on three axes,
    specific force z) at least as well as the anchors' equation-error method on the same split
    (the accelerometer's lag and the rotors' spin-up reaction are in its model)."""
    from hexajax.cli import main
    from hexajax.config import read_vehicle

    out = tmp_path / "id"
    code = main(
        [
            "identify",
            f"{CRAZYFLIE / 'log10'}@35:65",
            f"{CRAZYFLIE / 'log15'}@55:90",
            "--config",
            str(ROOT / "examples" / "crazyflie.toml"),
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert code == 0
    doc = json.loads((out / "identification.json").read_text())
    oe, ee = doc["held_out"]["output error"], doc["held_out"]["equation error"]
    for k in ("angular_acceleration_x", "angular_acceleration_y", "specific_force_z"):
        assert oe[k]["r2"] >= ee[k]["r2"] > 0.5, k
    # yaw: the drag torque's swings are small against the differentiated gyro's noise
    assert oe["angular_acceleration_z"]["r2"] >= ee["angular_acceleration_z"]["r2"] > 0.0
    p = doc["parameters"]
    for k in ("inertia_xx", "inertia_yy"):
        # published: 1.03e-5 .. 1.66e-5 kg m² (notebook, Förster); a factor of 3 either side
        assert 0.5e-5 < p[k]["value"] < 5e-5 and p[k]["stderr"] < 0.3 * p[k]["value"]
        assert p[k]["source"] == "output error"
    assert p["inertia_zz"]["source"].startswith("held")
    # the logged specific force lags the gyro (docs/identification.md): 26 ± 3 ms here
    assert 0.01 < p["accel_lag"]["value"] < 0.05 and p["accel_lag"]["source"] == "output error"
    vehicle = read_vehicle(tomllib.loads((out / "vehicle.toml").read_text()))
    assert float(vehicle.mass) == 0.027
    envelope = tomllib.loads((out / "envelope.toml").read_text())["envelope"]
    assert envelope["inertia_scale"][0] < 1.0 < envelope["inertia_scale"][1]
    # the rotors' thrust and the motor lag are fitted with standard errors: their ± k σ too
    rel = {k: p[k]["stderr"] / p[k]["value"] for k in ("thrust_coeff", "motor_bandwidth")}
    for axis, k in (("thrust_scale", "thrust_coeff"), ("motor_lag_scale", "motor_bandwidth")):
        assert envelope[axis] == pytest.approx([1.0 - 3.0 * rel[k], 1.0 + 3.0 * rel[k]]), axis
    for name in ("REPORT.md", "held_out.png", "thrust_curve.png", "health.png"):
        assert (out / name).stat().st_size > 0
    # a second run refuses to overwrite, one line, exit 2
    assert (
        main(
            [
                "identify",
                str(CRAZYFLIE / "log15"),
                "--config",
                str(ROOT / "examples" / "crazyflie.toml"),
                "--out",
                str(out),
            ]
        )
        == 2
    )
    assert "exists" in capsys.readouterr().err


def test_identify_needs_the_mass(tmp_path, capsys):
    from hexajax.cli import main

    cfg = tmp_path / "v.toml"
    cfg.write_text("[vehicle]\nmotor_bandwidth = 30.0\n")
    assert main(["identify", "x.csv", "--config", str(cfg), "--out", str(tmp_path / "o")]) == 2
    assert "the vehicle's mass is needed" in capsys.readouterr().err


@pytest.fixture(scope="module")
def round_trip(tmp_path_factory):
    """A hexacopter with known parameters and rotor 3 at α = 0.7, flown by hexajax (closed
    loop, noisy IMU with 5 ms latency), written as a CSV log and identified from it."""
    from hexajax.identify import synthetic
    from hexajax.identify.run import identify
    from hexajax.vehicle import VehicleParams

    prior = VehicleParams.default()
    truth = prior.replace(inertia=np.asarray(prior.inertia) * 1.2, motor_bandwidth=25.0)
    path = tmp_path_factory.mktemp("round_trip") / "flight.csv"
    synthetic.fly(truth, damaged_rotor=3, alpha=0.7, duration=20.0).to_csv(path, index=False)
    return truth, identify([(str(path), None)], prior)


def test_round_trip_recovers_the_vehicle_and_the_damaged_rotor(round_trip):
    truth, result = round_trip
    v = result.values
    assert v["thrust_coeff"] == pytest.approx(float(truth.thrust_coeff), rel=0.02)
    # tolerances: the spread over three flights (docs/identification.md#round-trip), where the
    # IMU's 5 ms latency trades against the motor lag
    assert v["motor_bandwidth"] == pytest.approx(25.0, rel=0.15)
    for i, axis in enumerate("xy"):
        assert v[f"inertia_{axis}{axis}"] == pytest.approx(float(truth.inertia[i]), rel=0.08)
    health = np.array([v[f"health_{i}"] for i in range(1, 7)])
    assert int(np.argmin(health)) == 2 and health[2] == pytest.approx(0.7, abs=0.05)
    assert np.all(np.abs(np.delete(health, 2) - 1.0) < 0.08)
    assert result.source["health_3"] == "output error" and result.stderr["health_3"] < 0.05
    # the damaged rotor's true value within 2 standard errors
    assert abs(health[2] - 0.7) < 2 * result.stderr["health_3"]


@needs_logs
def test_gazebo_csv_recovers_its_rotor_constants():
    """The data-driven-dynamics CSV of PX4 SITL's iris: its thrust and torque constants
    (motorConstant 5.84e-6, momentConstant 0.06) come back from a prior 30-40 % off, its
    rotor drag from none."""
    from hexajax.config import read_vehicle
    from hexajax.identify.run import identify

    vehicle = read_vehicle(tomllib.loads((ROOT / "examples" / "iris.toml").read_text()))
    result = identify([(str(LOGS / "gazebo_quadrotor" / "quadrotor_model.csv"), None)], vehicle)
    assert result.values["thrust_coeff"] == pytest.approx(5.84e-6, rel=0.1)
    assert result.values["moment_coeff"] == pytest.approx(0.06 * 5.84e-6, rel=0.1)
    # rotorDragCoefficient 1.75e-4, from the CSV's velocities rotated into the body
    assert result.values["rotor_drag_coeff"] == pytest.approx(1.75e-4, rel=0.2)
    assert result.metrics["output error"]["specific_force_x"]["r2"] > 0.95


# --- ArduPilot DataFlash: a log written here in the format's own terms ----------------------

DF_HEAD = b"\xa3\x95"
DF_TYPES = {  # name: (id, struct format, DataFlash format, columns)
    "PARM": (64, "<Q16sf", "QNf", "TimeUS,Name,Value"),
    "RCOU": (65, "<QHHHH", "QHHHH", "TimeUS,C1,C2,C3,C4"),
    "IMU": (66, "<QBffffff", "QBffffff", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ"),
}


def _df_fmt(msg_id: int, fmt: str, name: str, df_format: str, columns: str) -> bytes:
    length = 3 + struct.calcsize(fmt)
    payload = struct.pack(
        "<BB4s16s64s", msg_id, length, name.encode(), df_format.encode(), columns.encode()
    )
    return DF_HEAD + bytes([128]) + payload


def _df_message(name: str, *values) -> bytes:
    msg_id, fmt, _, _ = DF_TYPES[name]
    return DF_HEAD + bytes([msg_id]) + struct.pack(fmt, *values)


def dataflash_log(path: Path, t, u, gyro_flu, accel_flu, params: dict) -> None:
    """A DataFlash log of a quadrotor: PARM rows, RCOU as PWM 1000 + 1000 u, IMU in FRD."""
    frd = np.array([1.0, -1.0, -1.0])
    out = [_df_fmt(128, "<BB4s16s64s", "FMT", "BBnNZ", "Type,Length,Name,Format,Columns")]
    out += [_df_fmt(i, f, n, d, c) for n, (i, f, d, c) in DF_TYPES.items()]
    out += [_df_message("PARM", 0, k.encode(), float(v)) for k, v in params.items()]
    for k in range(len(t)):
        us = int(round(t[k] * 1e6)) + 1
        out.append(_df_message("RCOU", us, *(int(round(1000 + 1000 * x)) for x in u[k])))
        out.append(_df_message("IMU", us, 0, *(gyro_flu[k] * frd), *(accel_flu[k] * frd)))
    path.write_bytes(b"".join(out))


COPTER = {
    "FRAME_CLASS": 1,
    "MOT_PWM_MIN": 1000,
    "MOT_PWM_MAX": 2000,
    **{f"SERVO{i}_FUNCTION": 32 + i for i in range(1, 5)},
}


def _flight(n=400, dt=0.005):
    rng = np.random.default_rng(3)
    t = np.arange(n) * dt
    u = 0.5 + 0.1 * rng.uniform(-1, 1, (n, 4))
    gyro = rng.normal(0, 0.2, (n, 3))
    accel = np.column_stack([rng.normal(0, 0.2, (n, 2)), 9.8 + rng.normal(0, 0.2, n)])
    return t, u, gyro, accel


def test_dataflash_reader_gives_the_flight_back_in_hexajax_frame(tmp_path):
    pytest.importorskip("pymavlink")
    t, u, gyro, accel = _flight()
    path = tmp_path / "copter.bin"
    dataflash_log(path, t, u, gyro, accel, COPTER)
    s = logs.read(path)
    np.testing.assert_allclose(s.command.values, np.round(1000 * u) / 1000, atol=1e-9)
    np.testing.assert_allclose(s.gyro.values, gyro, atol=1e-5)  # float32 in the log
    np.testing.assert_allclose(s.accel.values, accel, atol=1e-5)
    np.testing.assert_allclose(np.diff(s.gyro.t), np.diff(t), atol=1e-6)  # TimeUS in µs
    assert s.rpm is None and "MOT_PWM_MIN/MAX" in s.notes[0]


@pytest.mark.parametrize(
    "params, message",
    [
        ({**COPTER, "Q_ENABLE": 1}, "not a multicopter log"),
        ({k: v for k, v in COPTER.items() if k != "FRAME_CLASS"}, "not a multicopter log"),
        ({k: v for k, v in COPTER.items() if "SERVO" not in k}, "no SERVOn_FUNCTION is a motor"),
    ],
)
def test_dataflash_refusals_are_one_line(tmp_path, params, message):
    pytest.importorskip("pymavlink")
    path = tmp_path / "x.bin"
    dataflash_log(path, *_flight(50), params)
    with pytest.raises(LogError, match=message):
        logs.read(path)


def test_a_decision_near_its_threshold_is_called_marginal():
    """Held or fitted by a standard error within MARGINAL of the limit: one warning each (the
    Crazyflie's spin-down ratio flipped between the two across runs)."""
    from hexajax.identify.output_error import MARGINAL, marginal

    ratios = {"held_near": 1.2, "fitted_near": 0.8, "fitted_well": 0.3, "held_far": 2 * MARGINAL}
    lines = marginal(ratios, held={"held_near", "held_far"})
    assert [line.split(":")[0] for line in lines] == ["held_near", "fitted_near"]
    assert "1.20× the limit" in lines[0] and "80% of the limit" in lines[1]
