"""ArduPilot DataFlash logs (``.bin``), read with pymavlink's DFReader (an optional extra:
``pip install 'hexajax[ardupilot]'``).

Rotor commands: ``RCOU`` channels whose ``SERVOn_FUNCTION`` is a motor (33..40 = motors 1..8,
82..85 = 9..12), normalised with ``MOT_PWM_MIN/MAX``; gyro and accelerometer: the first
``IMU`` instance; rotor speeds: ``ESC.RPM``. ArduPilot's body frame is FRD: y and z are negated
into hexajax's FLU. Only copters are read (a log with ``FRAME_CLASS``, without ``Q_ENABLE``).
"""

from __future__ import annotations

import numpy as np

from hexajax.logs.flightlog import LogError, Streams, check_stream

FRD = np.array([1.0, -1.0, -1.0])
MOTOR_FUNCTIONS = {**{33 + k: k for k in range(8)}, **{82 + k: 8 + k for k in range(4)}}


def read(path, name: str) -> Streams:
    try:
        from pymavlink import DFReader
    except ImportError:
        raise LogError(
            f"{name}: reading ArduPilot DataFlash logs needs pymavlink: "
            "pip install 'hexajax[ardupilot]'"
        ) from None
    try:
        log = DFReader.DFReader_binary(str(path), zero_time_base=True)
        rows: dict[str, list] = {"RCOU": [], "IMU": [], "ESC": []}
        params: dict[str, float] = {}
        while True:
            m = log.recv_match(type=["RCOU", "IMU", "ESC", "PARM"])
            if m is None:
                break
            kind = m.get_type()
            if kind == "PARM":
                params.setdefault(m.Name, float(m.Value))
            elif kind != "IMU" or getattr(m, "I", 0) == 0:
                rows[kind].append(m.to_dict())
    except LogError:
        raise
    except Exception as e:  # DFReader raises bare exceptions for damaged files
        raise LogError(f"{name}: not a readable DataFlash log ({type(e).__name__})") from None
    if params.get("Q_ENABLE", 0) or "FRAME_CLASS" not in params:
        raise LogError(
            f"{name}: not a multicopter log (no FRAME_CLASS, or a QuadPlane's "
            "Q_ENABLE): fixed-wing and VTOL logs cannot be identified"
        )
    for kind in ("RCOU", "IMU"):
        if not rows[kind]:
            raise LogError(f"{name}: the log has no {kind} messages")
    motors = {}
    for ch in range(1, 17):
        k = MOTOR_FUNCTIONS.get(int(params.get(f"SERVO{ch}_FUNCTION", -1)))
        if k is not None:
            motors[k] = ch
    if not motors:
        raise LogError(f"{name}: no SERVOn_FUNCTION is a motor (33..40, 82..85)")
    order = [motors[k] for k in sorted(motors)]
    rcou = rows["RCOU"]
    t = np.array([r["TimeUS"] for r in rcou]) * 1e-6
    lo, hi = (
        params.get("MOT_PWM_MIN", 1000.0) or 1000.0,
        params.get("MOT_PWM_MAX", 2000.0) or 2000.0,
    )
    pwm = np.array([[r.get(f"C{ch}", np.nan) for ch in order] for r in rcou], float)
    command = check_stream(name, "RCOU", t, np.clip((pwm - lo) / (hi - lo), 0.0, 1.0))
    imu = rows["IMU"]
    ti = np.array([r["TimeUS"] for r in imu]) * 1e-6
    gyro = check_stream(
        name, "IMU.Gyr", ti, np.array([[r["GyrX"], r["GyrY"], r["GyrZ"]] for r in imu]) * FRD
    )
    accel = check_stream(
        name, "IMU.Acc", ti, np.array([[r["AccX"], r["AccY"], r["AccZ"]] for r in imu]) * FRD
    )
    rpm = None
    n = len(order)
    esc = [r for r in rows["ESC"] if r.get("Instance", 0) < n]
    if esc:
        te = np.array([r["TimeUS"] for r in esc if r["Instance"] == 0]) * 1e-6
        per = [np.array([r["RPM"] for r in esc if r["Instance"] == i]) for i in range(n)]
        m = min(len(te), *(len(p) for p in per))
        if m > 1:
            rpm = check_stream(
                name, "ESC.RPM", te[:m], np.stack([p[:m] for p in per], -1) * np.pi / 30
            )
    return Streams(
        name,
        command,
        gyro,
        accel,
        rpm=rpm,
        notes=(f"commands: RCOU PWM normalised by MOT_PWM_MIN/MAX ({lo:g}..{hi:g})",),
    )
