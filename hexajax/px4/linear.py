"""What PX4's gains and filters predict for a roll step: the roll axis of the px4 controller on
the vehicle linearised at hover, written independently of the rollout (numpy, one axis).

    attitude P (2 sin(e/2) on the quaternion's roll part) → rate PID (gyro Butterworth, the
    D-term's first-order low-pass of its difference quotient, K·(P, I, D), FF, integrator fade
    and limit) → torque τ_n →
    roll moment G τ_n through the motor lag → I_xx φ̈

G is the moment one unit of normalised roll torque makes at hover: PX4's roll mix m_i moves
rotor i's output by m_i τ_n, its speed by (Ω_max − Ω_min) m_i τ_n, its thrust by
2 b Ω_h (Ω_max − Ω_min) m_i τ_n. Half the rotors speed up (time constant 1/λ_up) and half slow
down (1/(λ ρ_down)) whichever way the command moves, so the moment follows the mean of the two
first-order lags. ``tests/test_px4.py`` compares this with the 6-DOF flight.
"""

from __future__ import annotations

import math

import numpy as np

from hexajax import filters


def roll_moment_gain(controller, vehicle) -> float:
    """G [N m per unit of normalised roll torque] at hover."""
    from hexajax.px4 import allocation
    from hexajax.px4.controller import vehicle_geometry

    frame = controller.airframe
    e = (
        allocation.effectiveness(*vehicle_geometry(vehicle))
        if frame is None
        else frame.effectiveness()
    )
    m = np.asarray(allocation.mix(e, allocation.scales(e)))[:, 0]
    y = np.asarray(vehicle.rotor_positions())[:, 1]  # hexajax: roll moment Σ y_i thrust_i
    hover = float(vehicle.hover_rotor_speed())
    span = float(vehicle.rotor_speed_max - vehicle.rotor_speed_min)
    # FRD roll = FLU roll: a positive mix entry lifts rotor i; its moment is y_i times its thrust.
    return float(np.sum(y * 2.0 * vehicle.thrust_coeff * hover * span * m))


def roll_step(controller, vehicle, times, roll_cmd, dt) -> np.ndarray:
    """Roll angle [rad] at ``times`` (every dt from 0) for the roll command ``roll_cmd`` [rad]
    (one per time), starting level at rest."""
    g = controller.gains
    gain = roll_moment_gain(controller, vehicle)
    inertia = float(np.asarray(vehicle.inertia)[0])
    gyro = tuple(float(c) for c in filters.butterworth(min(g.imu_gyro_cutoff, 0.45 / dt), dt))
    dgyro = float(filters.alpha(g.imu_dgyro_cutoff, dt))
    up = 1.0 - math.exp(-float(vehicle.motor_bandwidth) * dt)
    down = 1.0 - math.exp(-float(vehicle.motor_bandwidth * vehicle.motor_spin_down_ratio) * dt)
    kp, ki, kd = (g.mc_rollrate_k * v for v in (g.mc_rollrate_p, g.mc_rollrate_i, g.mc_rollrate_d))
    rate_max = math.radians(g.mc_rollrate_max)
    phi = p = last = accel = integral = lag_up = lag_down = 0.0
    gs = (0.0, 0.0)
    out = np.empty(len(times))
    for k, cmd in enumerate(roll_cmd):
        out[k] = phi
        gs, rate = filters.biquad_step(gyro, gs, p)
        accel += dgyro * ((rate - last) / dt - accel)
        last = rate
        rate_sp = g.mc_roll_p * 2.0 * math.sin((cmd - phi) / 2.0)
        rate_sp = min(max(rate_sp, -rate_max), rate_max)
        error = rate_sp - rate
        torque = kp * error + integral - kd * accel + g.mc_rollrate_ff * rate_sp
        fade = max(0.0, 1.0 - (error / math.radians(400.0)) ** 2)
        integral = float(
            np.clip(integral + fade * ki * error * dt, -g.mc_rr_int_lim, g.mc_rr_int_lim)
        )
        moment_cmd = gain * torque
        lag_up += up * (moment_cmd - lag_up)
        lag_down += down * (moment_cmd - lag_down)
        accel_body = 0.5 * (lag_up + lag_down) / inertia
        phi += p * dt + 0.5 * accel_body * dt * dt
        p += accel_body * dt
    return out
