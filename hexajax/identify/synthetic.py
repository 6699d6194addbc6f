"""A flight log with known truth (the round trip of docs/identification.md): hexajax flies a
vehicle, closed loop under TDC, through roll and pitch steps with one rotor damaged, and writes
what an IMU and the ESC commands would have logged, with sensor noise and latency."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from hexajax.dynamics import hub_positions
from hexajax.faults import Faults
from hexajax.identify import model
from hexajax.vehicle import VehicleParams

GYRO_NOISE = 0.01  # [rad/s] white, per sample
ACCEL_NOISE = 0.1  # [m/s²]
LATENCY_S = 0.005  # the IMU's samples lag the truth by this
EXCITATION_OMEGA_N = 6.0  # [rad/s] the flying controller's roll/pitch reference bandwidth


def steps(duration: float, seed: int, every: float = 0.4, amplitude_deg: float = 10.0):
    """A schedule of random roll and pitch steps (the excitation)."""
    from hexajax.scenario import CommandSchedule

    rng = np.random.default_rng(seed)
    times = np.arange(0.0, duration, every)
    angles = np.radians(amplitude_deg) * rng.uniform(-1, 1, (len(times), 2))
    angles[0] = 0.0
    values = np.column_stack([np.full(len(times), 10.0), angles, np.zeros(len(times))])
    return CommandSchedule(times, values)


def fly(
    vehicle: VehicleParams,
    damaged_rotor: int,
    alpha: float,
    duration: float = 20.0,
    dt: float = 0.005,
    seed: int = 0,
) -> pd.DataFrame:
    """The flight as a CSV table of hexajax's log format (hexajax.logs.csvlog)."""
    from hexajax.control import TDC, TDCGains
    from hexajax.rollout import simulate
    from hexajax.scenario import Scenario

    faults = Faults.make([dict(motor=damaged_rotor, onset=0.0, alpha=alpha)])
    scenario = Scenario.hover(vehicle, duration=duration, dt=dt, faults=faults)
    scenario = dataclasses.replace(scenario, commands=steps(duration, seed))
    # A brisk TDC (the paper's ω_n of 1–1.5 rad/s barely moves the rotors): the excitation
    gains = TDCGains(
        omega_n=np.array([EXCITATION_OMEGA_N] * 2),
        zeta=np.array([0.7, 0.7]),
        b_hat_inv=np.asarray(vehicle.inertia)[:2].copy(),
        tau=np.array([30.0, 30.0]),
    )
    traj = simulate(vehicle, TDC(gains), scenario, jax.random.PRNGKey(seed))
    q = np.asarray(traj.quaternion)
    rot = _rotations(q)
    v_body = np.einsum("mji,mj->mi", rot, np.asarray(traj.velocity))
    hubs = hub_positions(vehicle)
    _, force = jax.vmap(lambda w, s, u: model.rates(vehicle, hubs, w, s, u))(
        jnp.asarray(traj.body_rates), jnp.asarray(traj.rotor_speed), jnp.asarray(v_body)
    )
    rng = np.random.default_rng(seed + 1)
    lag = int(round(LATENCY_S / dt))
    gyro = np.roll(np.asarray(traj.body_rates), lag, axis=0)
    accel = np.roll(np.asarray(force), lag, axis=0)
    gyro[:lag], accel[:lag] = gyro[lag], accel[lag]
    gyro = gyro + GYRO_NOISE * rng.standard_normal(gyro.shape)
    accel = accel + ACCEL_NOISE * rng.standard_normal(accel.shape)
    u = np.asarray(traj.rotor_command) / float(vehicle.rotor_speed_max)
    table = {"t": np.asarray(traj.t)}
    table |= {f"u{i + 1}": u[:, i] for i in range(u.shape[1])}
    table |= {f"gyro_{a}": gyro[:, i] for i, a in enumerate("xyz")}
    table |= {f"acc_{a}": accel[:, i] for i, a in enumerate("xyz")}
    table |= {f"v{a}": v_body[:, i] for i, a in enumerate("xyz")}
    table["airborne"] = np.ones(len(table["t"]))
    return pd.DataFrame(table)


def _rotations(q: np.ndarray) -> np.ndarray:
    """(m, 3, 3) body→inertial rotation matrices of [w, x, y, z] quaternions."""
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )
