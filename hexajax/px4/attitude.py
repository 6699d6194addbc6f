"""PX4's multicopter attitude law (mc_att_control's AttitudeControl, the proportional law of
the v1.15–v1.16 release line) and rate law (mc_rate_control's RateControl), written from their
equations. Vectors here are in hexajax's body frame (x forward, y left, z up); PX4 works in
x forward, y right, z down. Both laws are linear per axis with gains and limits symmetric in
sign, so they act the same in either frame.

Attitude: with q the attitude and q_d the set point,
  - q_red: q_d's thrust axis reached from q's by the shortest rotation (yaw left out);
  - the yaw part of q_red⁻¹ q_d is scaled by ``MC_YAW_WEIGHT`` w;
  - e = 2 imag(canonical(q⁻¹ q_d')), and the rate set point is
    (MC_ROLL_P, MC_PITCH_P, MC_YAW_P / w) ∘ e, each axis bounded by its MC_*RATE_MAX.
  PX4 rescales the yaw angle with acos/asin of the yaw quaternion's parts; atan2 of them is
  the same angle on a unit yaw quaternion, with a finite gradient at zero error.

Rate: torque = K P e + I_int − K D ω̇ + FF ω_sp (normalised torque), with e = ω_sp − ω. The
integral grows by K I e dt scaled by max(0, 1 − (e / 400°/s)²), not toward a torque the
allocator could not realise, and is bounded by MC_*_INT_LIM. ω is the gyro low-passed at
IMU_GYRO_CUTOFF; ω̇ the difference quotient of ω, low-passed (first order) at IMU_DGYRO_CUTOFF.
"""

from __future__ import annotations

import math

import jax.numpy as jnp

INTEGRAL_RATE = math.radians(400.0)  # rate error at which the integral stops growing
YAW_WEIGHT_MIN = 1e-4  # below it PX4 does not rescale MC_YAW_P


def qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def qinv(q):
    return (q[0], -q[1], -q[2], -q[3])


def canonical(q):
    """The one of ±q with a non-negative real part."""
    s = jnp.where(q[0] < 0, -1.0, 1.0)
    return tuple(s * c for c in q)


def z_axis(q):
    """The body z axis in the world frame (third column of R(q))."""
    w, x, y, z = q
    return (2 * (x * z + w * y), 2 * (y * z - w * x), w * w - x * x - y * y + z * z)


def shortest_rotation(u, v):
    """The quaternion of the shortest rotation taking unit vector u to v; for u = −v (PX4's
    choice) a half turn about an axis perpendicular to u: u × the unit axis of u's smallest
    component."""
    cross = (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])
    dot = u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
    opposite = (sum(c * c for c in cross) < 1e-10) & (dot < 0)
    a = [jnp.abs(c) for c in u]
    smallest = [(a[0] <= a[1]) & (a[0] <= a[2]), (a[1] < a[0]) & (a[1] <= a[2])]
    e = (
        jnp.where(smallest[0], 1.0, 0.0),
        jnp.where(smallest[1], 1.0, 0.0),
        jnp.where(smallest[0] | smallest[1], 0.0, 1.0),
    )
    half = (u[1] * e[2] - u[2] * e[1], u[2] * e[0] - u[0] * e[2], u[0] * e[1] - u[1] * e[0])
    q = (
        jnp.where(opposite, 0.0, 1.0 + dot),
        *(jnp.where(opposite, h, c) for h, c in zip(half, cross)),
    )
    norm = jnp.sqrt(sum(c * c for c in q) + 1e-30)
    return tuple(c / norm for c in q)


def rate_setpoint(q, qd, gains_p, yaw_weight, rate_max):
    """(3,) body rate set point [rad/s] of attitude q toward set point qd (unit quaternions as
    4-tuples); ``gains_p`` (3,) MC_ROLL_P, MC_PITCH_P, MC_YAW_P; ``rate_max`` (3,) [rad/s]."""
    w = jnp.clip(yaw_weight, 0.0, 1.0)
    tilt = shortest_rotation(z_axis(q), z_axis(qd))
    # PX4's corner case (thrust axes all but opposite): the full set point.
    degenerate = (jnp.abs(tilt[1]) > 1 - 1e-5) | (jnp.abs(tilt[2]) > 1 - 1e-5)
    red = tuple(jnp.where(degenerate, d, r) for d, r in zip(qd, qmul(tilt, q)))
    dyaw = canonical(qmul(qinv(red), qd))
    half = jnp.arctan2(dyaw[3], dyaw[0]) * w
    qd = qmul(red, (jnp.cos(half), 0.0, 0.0, jnp.sin(half)))
    qe = canonical(qmul(qinv(q), qd))
    error = 2.0 * jnp.stack(qe[1:])
    p = jnp.stack(
        [
            gains_p[0],
            gains_p[1],
            jnp.where(w > YAW_WEIGHT_MIN, gains_p[2] / jnp.maximum(w, YAW_WEIGHT_MIN), gains_p[2]),
        ]
    )
    return jnp.clip(error * p, -rate_max, rate_max)


def rate_torque(rate_sp, rates, accel, integral, kp, kd, ff):
    """PX4's rate law before the integral update: (3,) normalised torque."""
    return kp * (rate_sp - rates) + integral - kd * accel + ff * rate_sp


def integrate(integral, error, ki, limit, saturation, dt):
    """The integral after one step: no growth toward a saturated side (``saturation`` (3,)
    +1 / −1 / 0), growth faded out with |error| up to 400°/s, bounded by ``limit``."""
    error = jnp.where(saturation > 0, jnp.minimum(error, 0.0), error)
    error = jnp.where(saturation < 0, jnp.maximum(error, 0.0), error)
    fade = jnp.maximum(0.0, 1.0 - (error / INTEGRAL_RATE) ** 2)
    return jnp.clip(integral + fade * ki * error * dt, -limit, limit)
