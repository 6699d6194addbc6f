"""Quaternion and Euler-angle helpers.

Conventions (docs/physics.md §1): quaternion ``q = [w, x, y, z]`` rotates body-frame vectors into
the inertial frame (``v_I = R(q) v_B``); Euler angles are ZYX (yaw ψ, then pitch θ, then roll φ), so
``R = Rz(ψ) Ry(θ) Rx(φ)`` and ``C^{B/I}`` of eq. (1) is ``R.T``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from hexajax.vec import quat_rotation


def quat_to_matrix(q: jnp.ndarray) -> jnp.ndarray:
    """(3, 3) rotation matrix body→inertial of a unit quaternion (4,)."""
    return jnp.array(quat_rotation(tuple(q[i] for i in range(4))))


def euler_to_quat(euler: jnp.ndarray) -> jnp.ndarray:
    """ZYX Euler angles (3,) [φ, θ, ψ] [rad] → unit quaternion [w, x, y, z]."""
    euler = jnp.asarray(euler)
    cr, sr = jnp.cos(euler[0] / 2), jnp.sin(euler[0] / 2)
    cp, sp = jnp.cos(euler[1] / 2), jnp.sin(euler[1] / 2)
    cy, sy = jnp.cos(euler[2] / 2), jnp.sin(euler[2] / 2)
    return jnp.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def euler_components(q):
    """(φ, θ, ψ) [rad] of a unit quaternion given as any indexable [w, x, y, z]; θ ∈ [−π/2, π/2]."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    roll = jnp.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    # Clip keeps arcsin (and its gradient) finite at the ±90° singularity.
    sin_pitch = jnp.clip(2 * (w * y - z * x), -1 + 1e-7, 1 - 1e-7)
    pitch = jnp.arcsin(sin_pitch)
    yaw = jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def quat_to_euler(q: ArrayLike) -> jax.Array:
    """Unit quaternion (..., 4) → ZYX Euler angles (..., 3) [φ, θ, ψ] [rad]."""
    q = jnp.asarray(q)
    return jnp.stack(euler_components(tuple(q[..., i] for i in range(4))), axis=-1)


def euler_rate_components(euler, omega, trig=None):
    """(φ̇, θ̇, ψ̇) from Euler angles (φ, θ, ...) and body rates (p, q, r) (ZYX kinematics).

    ``trig``: optional precomputed (sin φ, cos φ, sin θ, cos θ).
    """
    p, q, r = omega[0], omega[1], omega[2]
    if trig is None:
        trig = (jnp.sin(euler[0]), jnp.cos(euler[0]), jnp.sin(euler[1]), jnp.cos(euler[1]))
    sr, cr, sp, cp = trig
    tp = sp / cp
    return p + (q * sr + r * cr) * tp, q * cr - r * sr, (q * sr + r * cr) / cp


def wrap_angle(a: jnp.ndarray) -> jnp.ndarray:
    """Wrap an angle to [−π, π)."""
    return jnp.mod(a + jnp.pi, 2 * jnp.pi) - jnp.pi
