"""PX4 ULog files, read with pyulog (PX4's own parser).

Rotor commands: ``actuator_outputs`` (PWM, normalised with ``PWM_MAIN_MIN/MAX``; the motor of
each output channel from ``PWM_MAIN_FUNCn`` = 101..112 where the log has it), else
``actuator_motors`` (PX4's normalised 0..1). Gyro and accelerometer: ``sensor_combined``;
rotor speeds: ``esc_status`` (rpm); airborne: ``vehicle_land_detected.landed``. Geometry:
``CA_ROTOR_COUNT`` and ``CA_ROTOR{i}_PX/PY/KM``. PX4's body frame is FRD: y and z are negated
into hexajax's FLU.
"""

from __future__ import annotations

import numpy as np

from hexajax.logs.flightlog import LogError, Stream, Streams, check_stream

FRD = np.array([1.0, -1.0, -1.0])
# MAV_TYPE values of multirotors: quad, coaxial, hexa, octo, tri, dodeca, deca (MAVLink).
MULTIROTOR_TYPES = {
    2: "quadrotor",
    3: "coaxial",
    13: "hexarotor",
    14: "octorotor",
    15: "tricopter",
    29: "dodecarotor",
    35: "decarotor",
}
ROTORS_OF_TYPE = {2: 4, 3: 2, 13: 6, 14: 8, 15: 3, 29: 12, 35: 10}
MOTOR_FUNCTION = 101  # PWM_MAIN_FUNCn of Motor 1


def _topic(ulog, name: str):
    for d in ulog.data_list:
        if d.name == name and d.multi_id == 0:
            return d
    return None


def _columns(d, prefix: str, count: int) -> np.ndarray:
    return np.stack([np.asarray(d.data[f"{prefix}[{i}]"], float) for i in range(count)], -1)


def _motor_channels(params: dict, n: int) -> list[int]:
    """Output channel (0-based) of each motor: PWM_MAIN_FUNCn where set, else channel i."""
    channels: dict[int, int] = {}
    for ch in range(16):
        function = params.get(f"PWM_MAIN_FUNC{ch + 1}")
        if function is not None and MOTOR_FUNCTION <= function < MOTOR_FUNCTION + 12:
            channels.setdefault(int(function) - MOTOR_FUNCTION, ch)
    if all(k in channels for k in range(n)):
        return [channels[k] for k in range(n)]
    return list(range(n))


def _pwm_range(params: dict, channel: int) -> tuple[float, float]:
    lo = params.get(f"PWM_MAIN_MIN{channel + 1}", -1)
    hi = params.get(f"PWM_MAIN_MAX{channel + 1}", -1)
    lo = lo if lo is not None and lo >= 0 else params.get("PWM_MAIN_MIN", 1000)
    hi = hi if hi is not None and hi >= 0 else params.get("PWM_MAIN_MAX", 2000)
    return float(lo), float(hi)


def read(path, name: str) -> Streams:
    try:
        from pyulog import ULog
    except ImportError:  # a core dependency; only a broken install lacks it
        raise LogError(f"{name}: reading ULog needs pyulog (pip install pyulog)") from None
    try:
        ulog = ULog(str(path))
    except Exception as e:  # pyulog raises bare exceptions for damaged files
        raise LogError(f"{name}: not a readable ULog file ({type(e).__name__})") from None
    params = dict(ulog.initial_parameters)
    kind = params.get("MAV_TYPE")
    if kind is not None and int(kind) not in MULTIROTOR_TYPES:
        raise LogError(
            f"{name}: MAV_TYPE {int(kind)} is not a multirotor (fixed-wing and VTOL "
            f"logs cannot be identified; multirotors: "
            f"{', '.join(MULTIROTOR_TYPES.values())})"
        )
    sensors = _topic(ulog, "sensor_combined")
    if sensors is None:
        raise LogError(f"{name}: the log has no sensor_combined topic (gyro, accelerometer)")
    t = sensors.data["timestamp"] * 1e-6
    gyro = check_stream(name, "sensor_combined.gyro_rad", t, _columns(sensors, "gyro_rad", 3) * FRD)
    accel_t = t + sensors.data["accelerometer_timestamp_relative"] * 1e-6
    accel = check_stream(
        name,
        "sensor_combined.accelerometer_m_s2",
        accel_t,
        _columns(sensors, "accelerometer_m_s2", 3) * FRD,
    )
    count = int(params.get("CA_ROTOR_COUNT", 0)) or None
    notes = []
    outputs, motors = _topic(ulog, "actuator_outputs"), _topic(ulog, "actuator_motors")
    if outputs is not None and "PWM_MAIN_MIN" in params:
        n = count or ROTORS_OF_TYPE.get(int(kind or 0)) or int(np.median(outputs.data["noutputs"]))
        channels = _motor_channels(params, n)
        pwm = _columns(outputs, "output", max(channels) + 1)[:, channels]
        ranges = np.array([_pwm_range(params, ch) for ch in channels])
        u = (pwm - ranges[:, 0]) / (ranges[:, 1] - ranges[:, 0])
        command = check_stream(
            name, "actuator_outputs", outputs.data["timestamp"] * 1e-6, np.clip(u, 0.0, 1.0)
        )
        notes.append("commands: actuator_outputs PWM normalised by PWM_MAIN_MIN/MAX")
    elif motors is not None:
        n = count or ROTORS_OF_TYPE.get(int(kind or 0), 4)
        u = _columns(motors, "control", n)
        command = check_stream(
            name,
            "actuator_motors",
            motors.data["timestamp"] * 1e-6,
            np.clip(np.nan_to_num(u), 0.0, 1.0),
        )
        notes.append("commands: actuator_motors (PX4's normalised thrust command)")
    else:
        raise LogError(
            f"{name}: the log has neither actuator_outputs (with PWM_MAIN_MIN) nor "
            "actuator_motors: no rotor commands"
        )
    n = command.values.shape[1]
    rpm = None
    esc = _topic(ulog, "esc_status")
    if esc is not None and all(f"esc[{i}].esc_rpm" in esc.data for i in range(n)):
        speeds = np.stack([esc.data[f"esc[{i}].esc_rpm"] for i in range(n)], -1) * np.pi / 30
        if np.any(speeds != 0):
            rpm = check_stream(
                name, "esc_status.esc_rpm", esc.data["timestamp"] * 1e-6, np.abs(speeds)
            )
    airborne = None
    land = _topic(ulog, "vehicle_land_detected")
    if land is not None:
        stamps, flying = land.data["timestamp"] * 1e-6, 1.0 - land.data["landed"]
        stamps = np.concatenate([stamps, [max(t[-1], stamps[-1]) + 1.0]])
        airborne = Stream(stamps, np.concatenate([flying, flying[-1:]])[:, None])
    positions = signs = None
    if count:
        try:
            xy = [(params[f"CA_ROTOR{i}_PX"], -params[f"CA_ROTOR{i}_PY"]) for i in range(count)]
            signs = -np.sign([params[f"CA_ROTOR{i}_KM"] for i in range(count)])
            positions = np.array(xy, float)
        except KeyError as e:
            raise LogError(
                f"{name}: CA_ROTOR_COUNT is {count} but {e.args[0]} is missing"
            ) from None
    return Streams(
        name,
        command,
        gyro,
        accel,
        rpm=rpm,
        airborne=airborne,
        positions=positions,
        spin_signs=signs,
        notes=tuple(notes),
    )
