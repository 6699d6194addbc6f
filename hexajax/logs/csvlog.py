"""Flight logs as CSV (docs/identification.md#csv-format).

hexajax's own columns: ``t`` [s]; ``u1..un`` normalised rotor commands (0..1), or ``pwm1..n``
with ``pwm_min``/``pwm_max`` given by the caller; ``gyro_x/y/z`` [rad/s] and ``acc_x/y/z``
(specific force, m/s²) in the body frame FLU (x forward, y left, z up); optional ``rpm1..n``
[rev/min], ``vx/vy/vz`` (body-frame velocity, m/s) and ``airborne`` (0/1).

Also read: the pre-processed CSV of ethz-asl/data-driven-dynamics (``timestamp`` [µs],
``u0..u3`` PWM 1000..2000, ``ang_vel_*``, ``acc_b_*`` and ``landed``, in PX4's FRD frame).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from hexajax.logs.flightlog import LogError, Stream, Streams, check_stream

FRD = np.array([1.0, -1.0, -1.0])


def _numbered(columns, prefix: str, start: int) -> list[str]:
    out, i = [], start
    while f"{prefix}{i}" in columns:
        out.append(f"{prefix}{i}")
        i += 1
    return out


def _need(df, columns, name):
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise LogError(f"{name}: missing column(s) {', '.join(missing)} (docs/identification.md)")
    return df[columns].to_numpy(float)


def read(path, name: str) -> Streams:
    try:
        df = pd.read_csv(path, comment="#")
    except (ValueError, UnicodeDecodeError, pd.errors.ParserError) as e:
        raise LogError(f"{name}: not a readable CSV ({' '.join(str(e).split())[:80]})") from None
    if "timestamp" in df.columns and "u0" in df.columns:
        return _data_driven_dynamics(df, name)
    t = _need(df, ["t"], name)[:, 0]
    u_cols, pwm_cols = _numbered(df.columns, "u", 1), _numbered(df.columns, "pwm", 1)
    if not u_cols and not pwm_cols:
        raise LogError(f"{name}: no rotor command columns (u1..un, or pwm1..n)")
    if u_cols:
        command = _need(df, u_cols, name)
        notes: tuple[str, ...] = ()
    else:
        pwm = _need(df, pwm_cols, name)
        command = (pwm - 1000.0) / 1000.0
        notes = ("commands: PWM normalised as (pwm - 1000) / 1000",)
    gyro = _need(df, ["gyro_x", "gyro_y", "gyro_z"], name)
    accel = _need(df, ["acc_x", "acc_y", "acc_z"], name)
    n = command.shape[1]
    rpm_cols = _numbered(df.columns, "rpm", 1)
    rpm = None
    if rpm_cols:
        if len(rpm_cols) != n:
            raise LogError(f"{name}: {len(rpm_cols)} rpm columns for {n} rotor commands")
        rpm = check_stream(name, "rpm", t, _need(df, rpm_cols, name) * np.pi / 30)
    velocity = None
    if {"vx", "vy", "vz"} <= set(df.columns):
        velocity = check_stream(name, "velocity", t, _need(df, ["vx", "vy", "vz"], name))
    airborne = None
    if "airborne" in df.columns:
        airborne = Stream(check_stream(name, "t", t, t).t, _need(df, ["airborne"], name))
    return Streams(
        name,
        check_stream(name, "commands", t, command),
        check_stream(name, "gyro", t, gyro),
        check_stream(name, "acc", t, accel),
        rpm=rpm,
        velocity=velocity,
        airborne=airborne,
        notes=notes,
    )


def _body_velocity(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rᵀ v: the world-frame velocities ``v`` (m, 3) in the body frame of the attitude
    quaternions ``q`` (m, 4) [w, x, y, z], body → world."""
    w, x, y, z = q.T
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    rotation = np.stack([np.stack(r, -1) for r in rows], -2)  # (m, 3, 3) body → world
    return np.einsum("mji,mj->mi", rotation, v)


def _data_driven_dynamics(df, name) -> Streams:
    """data-driven-dynamics' CSV: PX4 SITL outputs as PWM 1000..2000, body signals in FRD,
    ``vx/vy/vz`` in the world frame (NED) with ``q0..q3`` the attitude, body → NED: rotated
    into the body, they explain the body-frame specific force of rotor drag (correlation
    -0.999 on the iris CSV, against +0.98 unrotated)."""
    t = _need(df, ["timestamp"], name)[:, 0] * 1e-6
    u = (_need(df, _numbered(df.columns, "u", 0), name) - 1000.0) / 1000.0
    gyro = _need(df, ["ang_vel_x", "ang_vel_y", "ang_vel_z"], name) * FRD
    accel = _need(df, ["acc_b_x", "acc_b_y", "acc_b_z"], name) * FRD
    flying = 1.0 - _need(df, ["landed"], name) if "landed" in df.columns else None
    velocity = None
    if {"vx", "vy", "vz", "q0", "q1", "q2", "q3"} <= set(df.columns):
        world = _need(df, ["vx", "vy", "vz"], name)
        body = _body_velocity(_need(df, ["q0", "q1", "q2", "q3"], name), world) * FRD
        velocity = check_stream(name, "velocity", t, body)
    stream = check_stream(name, "timestamp", t, u)
    return Streams(
        name,
        stream,
        check_stream(name, "ang_vel", t, gyro),
        check_stream(name, "acc_b", t, accel),
        velocity=velocity,
        airborne=None if flying is None else Stream(stream.t, flying),
        notes=(
            "data-driven-dynamics CSV: u0..u3 PWM normalised as (pwm - 1000) / 1000, FRD "
            "frame turned into FLU, vx/vy/vz (NED) rotated into the body by q0..q3",
        ),
    )
