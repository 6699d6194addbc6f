"""Control allocation: wrench [T, τ_φ, τ_θ, τ_ψ] → rotor speed commands, giving up yaw first.

With Γ⁺ the pseudo-inverse of the (nominal, fault-unaware) effectiveness matrix, the squared-speed
request is split into thrust + roll/pitch and yaw, ``Ω² = base + s_y·y``, with ``s_y ∈ [0, 1]``
the largest scale that keeps every rotor inside its limits (PX4/ArduPilot practice: yaw is the
first axis to go). What still exceeds the limits is clipped rotor by rotor, so that a rotor
the allocator does not know to be dead (and whose command runs to a limit) does not shrink the
roll/pitch authority of the healthy ones.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from hexajax.fusion import share
from hexajax.numerics import safe_divide, safe_sqrt
from hexajax.pytree import pytree_dataclass, static_field
from hexajax.vehicle import VehicleParams, effectiveness_matrix


@pytree_dataclass
class Allocator:
    """Precomputed allocation data for one (model) vehicle."""

    gamma_pinv: jnp.ndarray  # (n, 4)
    sq_min: jnp.ndarray  # Ω_min² [rad²/s²]
    sq_max: jnp.ndarray  # Ω_max²
    moment_limit: jnp.ndarray  # (2,) bound on roll/pitch demands kept in memory [N m]
    smoothing: float = static_field(default=0.0)  # > 0: smooth rotor limits (optimisation only)

    @classmethod
    def for_vehicle(cls, vehicle: VehicleParams, smoothing: float = 0.0) -> Allocator:
        gamma = effectiveness_matrix(vehicle)
        pinv = gamma.T @ jnp.linalg.inv(gamma @ gamma.T)
        sq_max = vehicle.rotor_speed_max**2
        moment_limit = 0.5 * jnp.sum(jnp.abs(gamma[1:3]), axis=1) * sq_max
        return cls(pinv, vehicle.rotor_speed_min**2, sq_max, moment_limit, float(smoothing))

    def limit(self, request):
        """Clip a squared-speed request to [Ω_min², Ω_max²]; with ``smoothing`` = s a softplus
        clip of width s·Ω_max² (equal to the hard clip far from the limits, smooth near them)."""
        if not self.smoothing:
            return jnp.clip(request, self.sq_min, self.sq_max)
        width = self.smoothing * self.sq_max
        soft = jax.nn.softplus
        return (
            self.sq_min
            + width * soft((request - self.sq_min) / width)
            - width * soft((request - self.sq_max) / width)
        )


def _largest_feasible_scale(base: tuple, direction: tuple, lo, hi):
    """Largest s ∈ [0, 1] with lo ≤ base + s·direction ≤ hi for every rotor."""
    s = 1.0
    for b, d in zip(base, direction):
        room = jnp.where(d > 0, hi - b, lo - b)
        s = jnp.minimum(s, safe_divide(room, d, eps=1e-9, fill=jnp.inf))
    return jnp.clip(s, 0.0, 1.0)


def allocate_components(alloc: Allocator, thrust, roll_moment, pitch_moment, yaw_moment):
    """Rotor speed commands (n-tuple) [rad/s] for a wrench [N, N m, N m, N m], and a flag
    telling whether yaw was scaled down or a rotor clipped."""
    p = alloc.gamma_pinv
    n = p.shape[0]
    base = tuple(
        p[i, 0] * thrust + p[i, 1] * roll_moment + p[i, 2] * pitch_moment for i in range(n)
    )
    yaw_part = tuple(p[i, 3] * yaw_moment for i in range(n))
    s_yaw = share(_largest_feasible_scale(base, yaw_part, alloc.sq_min, alloc.sq_max))
    saturated = s_yaw < 1.0
    commands = []
    for b, y in zip(base, yaw_part):
        request = b + s_yaw * y
        squared = alloc.limit(request)
        saturated = saturated | (jnp.abs(squared - request) > 1e-6 * alloc.sq_max)
        commands.append(safe_sqrt(squared))
    return tuple(commands), saturated


def allocate(alloc: Allocator, wrench):
    """Array form: wrench (4,) → (rotor speed commands (n,) [rad/s], saturated flag)."""
    w = jnp.asarray(wrench)
    commands, saturated = allocate_components(alloc, w[0], w[1], w[2], w[3])
    return jnp.stack(commands), saturated
