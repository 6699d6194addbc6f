"""What makes a flight invalid whichever command flies it (simulate, sweep, tune and its
batches, certify, reproduce): checked once, here, on the parsed values before anything
compiles, each a one-line ``ConfigError``.

- a motor lag faster than the integration step resolves (RK4 diverges on it);
- a gyro low-pass above what the control rate runs (the rollout would clip it silently:
  ``dt = 0.05`` with the typical preset's 30 Hz flies a different filter than the one named),
  the sensor model's or a px4 controller's own (IMU_GYRO_CUTOFF, IMU_DGYRO_CUTOFF);
- a px4 controller whose rotor geometry (CA_ROTOR*) is not the vehicle's: rotor count, spin
  directions, or positions (``check_geometry``);
- a vehicle whose derived quantities are not a multirotor's (``check_vehicle``: thrust-to-weight
  from the whole table, whichever keys set it).
"""

from __future__ import annotations

from hexajax.errors import ConfigError

MOTOR_LAG_STEP_MAX = 2.5  # motor_bandwidth × dt: RK4 is stable on the motor lag below ≈ 2.78
# n b Ω_max² / (m g): below 1.05 no hover margin is left to control with; above 20 no multirotor
# flies (racing quadrotors reach ≈ 15), and the value is a typing error of a thrust coefficient.
THRUST_TO_WEIGHT = (1.05, 20.0)


def check_vehicle(vehicle, path: str = "vehicle.") -> None:
    """Refuse a vehicle whose derived quantities no multirotor has, however the table set them
    (thrust_coeff, thrust_coeff_linear, rotor_speed_max, mass, gravity, the rotor count)."""
    from hexajax.schema import beyond

    lo, hi = THRUST_TO_WEIGHT
    ratio = float(vehicle.thrust_to_weight())
    if not lo * (1 - 1e-9) <= ratio <= hi * (1 + 1e-9):  # a T/W solved for lands on a bound
        raise ConfigError(
            f"{path}thrust_to_weight: the vehicle's n T(Ω_max) / (m g) is "
            f"{beyond(ratio, lo if ratio < lo else hi)}; must be from {lo:g} to "
            f"{hi:g} (check thrust_coeff, thrust_coeff_linear, rotor_speed_max, "
            "mass and gravity)"
        )
    check_rotor_layout(vehicle, path)


CUTOFF_ROUNDOFF = 1e-6  # a tuned float32 cutoff at the edge may land this far above it
CONDITION_MAX = 1e6  # of an effectiveness: beyond it the mix amplifies round-off into the motors


def condition_number(e) -> float:
    """Of an effectiveness matrix (rows: the axes it must produce); inf where singular or not
    finite."""
    import numpy as np

    sv = np.linalg.svd(np.asarray(e, dtype=float), compute_uv=False)
    return float(sv[0] / sv[-1]) if np.all(np.isfinite(sv)) and sv[-1] > 0 else float("inf")


def check_rotor_layout(vehicle, path: str = "vehicle.") -> None:
    """Refuse rotors that cannot produce roll, pitch and the collective independently (every arm
    at one angle, all in a line): no allocator can fly them. (Yaw authority may be missing: the
    paper's fault-tolerant mode gives yaw up.)"""
    import numpy as np

    pos = np.asarray(vehicle.rotor_positions(), dtype=float)
    e = np.stack([pos[:, 1], pos[:, 0], np.ones(len(pos))])  # roll, pitch, collective
    if not condition_number(e) <= CONDITION_MAX:
        raise ConfigError(
            f"{path}arm_angles_deg: the rotors cannot produce roll, pitch and the "
            "collective independently (all on one arm or one line); give arms "
            "around the centre"
        )


def check_resolved(vehicle, dt: float, path: str = "") -> None:
    """Refuse a motor lag faster than the integration step resolves (it would diverge); with the
    optional asymmetric or quadratic motor terms, the fastest rate over the speed range."""
    rate = float(vehicle.max_motor_rate())
    product = rate * dt
    if product > MOTOR_LAG_STEP_MAX:
        raise ConfigError(
            f"vehicle.motor_bandwidth: the motor's fastest rate {rate:g} 1/s × "
            f"{path}dt {dt:g} s = {product:g}; the step cannot resolve the motor "
            f"lag above {MOTOR_LAG_STEP_MAX} (use a smaller dt)"
        )


def check_cutoff(cutoff: float, dt: float, path: str = "sensors.gyro_cutoff_hz") -> None:
    """A gyro low-pass the control rate can run (0.45 × 1/dt), or one ConfigError."""
    from hexajax.schema import beyond
    from hexajax.sensors import NYQUIST_FRACTION

    edge = NYQUIST_FRACTION / dt
    if cutoff > edge * (1.0 + CUTOFF_ROUNDOFF):
        raise ConfigError(
            f"{path}: at most {edge:g} Hz ({NYQUIST_FRACTION} × the {1 / dt:g} Hz "
            f"control rate of dt = {dt:g} s), got "
            f"{beyond(cutoff, edge)}"
        )


GEOMETRY_TOLERANCE = 0.1  # of the largest hub radius: a rotor PX4 believes elsewhere by more


def check_geometry(controller, vehicle, where: str = "px4.") -> None:
    """Refuse a px4 controller whose allocator geometry (CA_ROTOR*) is not the vehicle's: the
    rotor count, each rotor's spin direction (the sign of KM) and position. PX4's normalisation
    removes the unit of the positions, so they are compared as fractions of each geometry's
    largest hub radius, each rotor within GEOMETRY_TOLERANCE of it (PX4 motor i is hexajax
    rotor i + 1)."""
    import numpy as np

    frame = getattr(controller, "airframe", None)
    if getattr(controller, "kind", None) != "px4" or frame is None:
        return
    if frame.n_rotors != vehicle.n_rotors:
        raise ConfigError(
            f"{where}CA_ROTOR_COUNT is {frame.n_rotors}, the vehicle has "
            f"{vehicle.n_rotors} rotors (PX4 motor i is hexajax rotor "
            "i)"
        )
    from hexajax.px4.controller import vehicle_geometry

    px, py, km = (np.asarray(a, dtype=float) for a in vehicle_geometry(vehicle))
    fx, fy, fk = (np.asarray(a, dtype=float) for a in (frame.px, frame.py, frame.km))
    for i in np.flatnonzero(np.sign(fk) != np.sign(km)):
        turn = "counter-clockwise" if km[i] > 0 else "clockwise"
        raise ConfigError(
            f"{where}CA_ROTOR{i}_KM = {fk[i]:g}, but the vehicle's rotor {i + 1} "
            f"turns {turn} (KM sign {'+' if km[i] > 0 else '-'}): the parameters "
            "are of another airframe or motor order"
        )
    r_vehicle, r_frame = np.hypot(px, py).max(), np.hypot(fx, fy).max()
    off = np.hypot(fx / r_frame - px / r_vehicle, fy / r_frame - py / r_vehicle)
    k = int(np.argmax(off))
    if off[k] > GEOMETRY_TOLERANCE:
        raise ConfigError(
            f"{where}CA_ROTOR{k}_PX/PY = ({fx[k]:g}, {fy[k]:g}) is not where the "
            f"vehicle's rotor {k + 1} is ({px[k]:.4g}, {py[k]:.4g}) m FRD: "
            f"{off[k]:.2f} of the hub radius apart, more than "
            f"{GEOMETRY_TOLERANCE:g} (the parameters are of another airframe or "
            "motor order)"
        )


def check_flight(
    vehicle,
    dt: float,
    sensors: dict | None = None,
    path: str = "",
    controllers=(),
    source: str = "px4.",
) -> None:
    """Refuse a flight of ``vehicle`` at step ``dt`` that would not fly what it names.
    ``sensors``: {where (for the message): a Sensors, a preset name, or None (ideal)}; ``path``:
    the prefix of the config's ``dt`` (``flight.``); ``controllers``: those it flies; ``source``:
    where a px4 controller's parameters come from, for the message."""
    from hexajax.sensors import Sensors

    check_resolved(vehicle, dt, path)
    for c in controllers:
        if getattr(c, "kind", None) != "px4":
            continue
        check_geometry(c, vehicle, source)
        for name in ("imu_gyro_cutoff", "imu_dgyro_cutoff"):
            check_cutoff(float(getattr(c.gains, name)), dt, f"{source}{name.upper()}")
    for where, s in (sensors or {}).items():
        s = Sensors.preset(s) if isinstance(s, str) else s
        if s is not None and float(s.truth) < 0.5:  # ideal sensing reads no gyro
            check_cutoff(float(s.gyro_cutoff_hz), dt, where)
