"""What makes a flight invalid whichever command flies it (simulate, sweep, tune and its
batches, certify, reproduce): checked once, here, on the parsed values before anything
compiles, each a one-line ``ConfigError``.

- a motor lag faster than the integration step resolves (RK4 diverges on it);
- a gyro low-pass above what the control rate runs (the rollout would clip it silently:
  ``dt = 0.05`` with the typical preset's 30 Hz flies a different filter than the one named),
  the sensor model's or a px4 controller's own (IMU_GYRO_CUTOFF, IMU_DGYRO_CUTOFF);
- a px4 controller whose rotor geometry (CA_ROTOR_COUNT) is not the vehicle's rotor count.
"""

from __future__ import annotations

from hexajax.errors import ConfigError

MOTOR_LAG_STEP_MAX = 2.5  # motor_bandwidth × dt: RK4 is stable on the motor lag below ≈ 2.78


def check_resolved(vehicle, dt: float, path: str = "") -> None:
    """Refuse a motor lag faster than the integration step resolves (it would diverge); with the
    optional asymmetric or quadratic motor terms, the fastest rate over the speed range."""
    rate = float(vehicle.max_motor_rate())
    product = rate * dt
    if product > MOTOR_LAG_STEP_MAX:
        raise ConfigError(f"vehicle.motor_bandwidth: the motor's fastest rate {rate:g} 1/s × "
                          f"{path}dt {dt:g} s = {product:g}; the step cannot resolve the motor "
                          f"lag above {MOTOR_LAG_STEP_MAX} (use a smaller dt)")  # fmt: skip


def check_cutoff(cutoff: float, dt: float, path: str = "sensors.gyro_cutoff_hz") -> None:
    """A gyro low-pass the control rate can run (0.45 × 1/dt), or one ConfigError."""
    from hexajax.sensors import NYQUIST_FRACTION

    if cutoff > NYQUIST_FRACTION / dt:
        raise ConfigError(f"{path}: at most {NYQUIST_FRACTION / dt:g} Hz ({NYQUIST_FRACTION} × "
                          f"the {1 / dt:g} Hz control rate of dt = {dt:g} s), got "
                          f"{cutoff:g}")  # fmt: skip


def check_flight(vehicle, dt: float, sensors: dict | None = None, path: str = "",
                 controllers=()) -> None:  # fmt: skip
    """Refuse a flight of ``vehicle`` at step ``dt`` that would not fly what it names.
    ``sensors``: {where (for the message): a Sensors, a preset name, or None (ideal)}; ``path``:
    the prefix of the config's ``dt`` (``flight.``); ``controllers``: those it flies."""
    from hexajax.sensors import Sensors

    check_resolved(vehicle, dt, path)
    for c in controllers:
        if getattr(c, "kind", None) != "px4":
            continue
        frame = c.airframe
        if frame is not None and frame.n_rotors != vehicle.n_rotors:
            raise ConfigError(f"px4: CA_ROTOR_COUNT is {frame.n_rotors}, the vehicle has "
                              f"{vehicle.n_rotors} rotors (PX4 motor i is hexajax rotor "
                              "i)")  # fmt: skip
        for name in ("imu_gyro_cutoff", "imu_dgyro_cutoff"):
            check_cutoff(float(getattr(c.gains, name)), dt, f"px4.{name.upper()}")
    for where, s in (sensors or {}).items():
        s = Sensors.preset(s) if isinstance(s, str) else s
        if s is not None and float(s.truth) < 0.5:  # ideal sensing reads no gyro
            check_cutoff(float(s.gyro_cutoff_hz), dt, where)
