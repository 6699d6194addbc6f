"""Control allocation: wrench [T, τ_φ, τ_θ, τ_ψ] → rotor speed commands, giving up yaw first.

Two allocators (``ALLOCATORS``); a controller's ``features.allocator`` picks one.

``clip`` (the default, the paper's setting): with Γ⁺ the pseudo-inverse of the (nominal,
fault-unaware) effectiveness matrix, the squared-speed
request is split into thrust + roll/pitch and yaw, ``Ω² = base + s_y·y``, with ``s_y ∈ [0, 1]``
the largest scale that keeps every rotor inside its limits (PX4/ArduPilot practice: yaw is the
first axis to go). What still exceeds the limits is clipped rotor by rotor, so that a rotor
the allocator does not know to be dead (and whose command runs to a limit) does not shrink the
roll/pitch authority of the healthy ones.

``wls``: weighted least squares with rotor limits, solved exactly by a fixed number of active-set
iterations (``hexajax.boxqp``; Härkegård, IEEE CDC 2002)::

    min over x = Ω²/Ω_max² in [Ω_min²/Ω_max², 1]:  ‖W S (G x − v)‖² + λ ‖(I − G⁺G) x‖²

with S scaling each wrench row to its full range and W = diag(1, 1, 1, w_ψ), w_ψ ≪ 1: thrust and
roll/pitch are kept before yaw, and what one rotor cannot deliver is redistributed to the others
instead of being thrown away. The regulariser acts in the null space of G only, so a feasible
request is met up to the regulariser's bias (≤ 6e-5 of a row's full range, measured; it then
picks the solution nearest the pseudo-inverse's); rotors the fault detector has isolated
(``off``) are held at Ω_min (zero: off) and the rest re-solved. A cold start takes
WLS_ITERATIONS iterations; the control loop runs WLS_STEP_ITERATIONS per period, warm-started
from the previous one (docs/fault_tolerance.md).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from hexajax import boxqp
from hexajax.fusion import share
from hexajax.numerics import safe_divide, safe_sqrt
from hexajax.pytree import Leaf, Scalar, pytree_dataclass, static_field
from hexajax.vehicle import VehicleParams, effectiveness_matrix

YAW_WEIGHT = 0.1  # w_ψ: a unit of yaw shortfall costs 1 % of a unit of roll/pitch error
REGULARISATION = 1e-6  # bias on a feasible request: ≤ 6e-5 of a row's full range (measured)
WLS_ITERATIONS = 8  # from a cold start: enough for every random request of
# tests/test_allocation_qp.py, healthy or with one or two rotors off
WLS_STEP_ITERATIONS = 2  # per control period, warm-started from the previous one


@pytree_dataclass
class Allocator:
    """Precomputed allocation data for one (model) vehicle."""

    gamma_pinv: Leaf  # (n, 4)
    sq_min: Scalar  # Ω_min² [rad²/s²]
    sq_max: Scalar  # Ω_max²
    moment_limit: Leaf  # (2,) bound on roll/pitch demands kept in memory [N m]
    qp_h: Leaf  # (n, n) Hessian of the wls objective (in x = Ω²/Ω_max²)
    qp_k: Leaf  # (n, 4) wrench → linear term of the wls objective
    gamma: Leaf  # (4, n) effectiveness in x: wrench = gamma x
    smoothing: float = static_field(default=0.0)  # > 0: smooth rotor limits (optimisation only)

    @classmethod
    def for_vehicle(
        cls,
        vehicle: VehicleParams,
        smoothing: float = 0.0,
        yaw_weight: float = YAW_WEIGHT,
        regularisation: float = REGULARISATION,
    ) -> Allocator:
        """``yaw_weight`` w_ψ and ``regularisation`` λ (relative to the mean curvature of the
        wrench term) are the wls allocator's; the clip allocator ignores them."""
        gamma = effectiveness_matrix(vehicle)
        pinv = gamma.T @ jnp.linalg.inv(gamma @ gamma.T)
        sq_max = vehicle.rotor_speed_max**2
        moment_limit = 0.5 * jnp.sum(jnp.abs(gamma[1:3]), axis=1) * sq_max
        g = gamma * sq_max
        full_range = jnp.concatenate(
            [jnp.sum(g[:1], axis=1), 0.5 * jnp.sum(jnp.abs(g[1:]), axis=1)]
        )
        weight = jnp.array([1.0, 1.0, 1.0, yaw_weight]) / full_range
        k = g.T * (weight**2)[None, :]  # (n, 4)
        h = k @ g
        null = jnp.eye(g.shape[1]) - pinv @ gamma  # projector onto the null space of Γ
        h = h + regularisation * jnp.trace(h) / g.shape[1] * null
        return cls(
            pinv,
            vehicle.rotor_speed_min**2,
            sq_max,
            moment_limit,
            0.5 * (h + h.T),
            k,
            g,
            float(smoothing),
        )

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
    s: Scalar = 1.0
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


def wls_start(alloc: Allocator, rotor_speed: tuple):
    """The wls allocator's warm-start state at t = 0: the rotors as they spin, none at a bound."""
    lo = alloc.sq_min / alloc.sq_max
    x = tuple(jnp.clip(w * w / alloc.sq_max, lo, 1.0) for w in rotor_speed)
    never = (jnp.zeros((), bool),) * len(x)
    return x, never, never


def allocate_wls(
    alloc: Allocator,
    thrust,
    roll_moment,
    pitch_moment,
    yaw_moment,
    off=None,
    start=None,
    iterations: int = WLS_ITERATIONS,
    tol: float = 1e-9,
):
    """The wls allocator: (rotor speed commands (n-tuple) [rad/s], whether a working rotor is at
    a limit, the solver state to warm-start the next step from). ``off``: n booleans, rotors
    held at the lowest speed Ω_min (isolated; 0 on the default vehicle: off); ``start``: the
    previous step's state (None: a cold start, the default ``iterations`` then solve any
    request exactly, ``hexajax.boxqp``)."""
    n = alloc.qp_k.shape[0]
    wrench = (thrust, roll_moment, pitch_moment, yaw_moment)
    k, h = alloc.qp_k, alloc.qp_h
    c = tuple(sum(k[i, r] * wrench[r] for r in range(4)) for i in range(n))
    lo_x = alloc.sq_min / alloc.sq_max
    lo, hi = (lo_x,) * n, (1.0,) * n
    hess = tuple(tuple(h[i, j] for j in range(n)) for i in range(n))
    if start is None:
        start = boxqp.cold_start(hess, c, lo, hi)
    locked = None if off is None else tuple(jnp.asarray(o) for o in off)
    x, _, state, _ = boxqp.solve(hess, c, lo, hi, iterations, start, locked, tol)
    off = locked if locked is not None else (jnp.zeros((), bool),) * n
    saturated = jnp.zeros((), bool)
    for i in range(n):
        saturated = saturated | (~off[i] & ((x[i] >= 1.0) | (x[i] <= lo_x)))
    return tuple(safe_sqrt(v * alloc.sq_max) for v in x), saturated, state
