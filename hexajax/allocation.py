"""Control allocation: wrench [T, τ_φ, τ_θ, τ_ψ] → rotor speed commands, giving up yaw first.

With Γ⁺ the pseudo-inverse of the (nominal) effectiveness matrix, the squared-speed request is
split into a thrust part, a roll/pitch part and a yaw part, ``Ω² = t + s_rp·m + s_y·y``. The
scales are the largest ``s_rp ∈ [0, 1]`` that keeps ``t + s_rp·m`` inside the rotor limits, then
the largest ``s_y ∈ [0, 1]`` that keeps the sum inside (PX4/ArduPilot practice: yaw is the first
axis to go). What still exceeds the limits (thrust alone out of range) is clipped.
"""

from __future__ import annotations

import jax.numpy as jnp

from hexajax._pytree import pytree_dataclass
from hexajax.numerics import safe_divide, safe_sqrt
from hexajax.vehicle import VehicleParams, effectiveness_matrix


@pytree_dataclass
class Allocator:
    """Precomputed allocation data for one (model) vehicle."""

    gamma: jnp.ndarray  # (4, n)
    gamma_pinv: jnp.ndarray  # (n, 4)
    sq_min: jnp.ndarray  # Ω_min² [rad²/s²]
    sq_max: jnp.ndarray  # Ω_max²
    moment_limit: jnp.ndarray  # (2,) bound on roll/pitch demands kept in memory [N m]

    @classmethod
    def for_vehicle(cls, vehicle: VehicleParams) -> Allocator:
        gamma = effectiveness_matrix(vehicle)
        pinv = gamma.T @ jnp.linalg.inv(gamma @ gamma.T)
        sq_max = vehicle.rotor_speed_max**2
        moment_limit = 0.5 * jnp.sum(jnp.abs(gamma[1:3]), axis=1) * sq_max
        return cls(gamma, pinv, vehicle.rotor_speed_min**2, sq_max, moment_limit)


def _largest_feasible_scale(base, direction, lo, hi):
    """Largest s ∈ [0, 1] with lo ≤ base + s·direction ≤ hi for every rotor."""
    room = jnp.where(direction > 0, hi - base, lo - base)
    limits = safe_divide(room, direction, eps=1e-9, fill=jnp.inf)
    return jnp.clip(jnp.min(limits), 0.0, 1.0)


def allocate(alloc: Allocator, wrench: jnp.ndarray):
    """Rotor speed commands (n,) [rad/s] for ``wrench`` (4,) [N, N m, N m, N m].

    Returns (rotor_command, achieved_wrench (4,) as Γ·Ω²_cmd, saturated flag).
    """
    p = alloc.gamma_pinv
    thrust_part = p[:, 0] * wrench[0]
    attitude_part = p[:, 1:3] @ wrench[1:3]
    yaw_part = p[:, 3] * wrench[3]
    base = thrust_part + attitude_part
    s_yaw = _largest_feasible_scale(base, yaw_part, alloc.sq_min, alloc.sq_max)
    request = base + s_yaw * yaw_part
    squared = jnp.clip(request, alloc.sq_min, alloc.sq_max)
    clipped = jnp.any(jnp.abs(squared - request) > 1e-6 * alloc.sq_max)
    saturated = (s_yaw < 1.0) | clipped
    return safe_sqrt(squared), alloc.gamma @ squared, saturated
