"""Controllability under rotor loss: the available control authority index (ACAI).

Du, Quan, Yang & Cai (J. Guidance Control Dyn. 38(5), 2015), docs/physics.md §7: with rotor forces
f_i ∈ [0, η_i K_i] mapped by B_f to [T, L, M, N], ACAI is the signed distance from the hover
point G = [m g, 0, 0, 0] to the boundary of the attainable set Ω = B_f U (a zonotope). It is
computed without an LP from the facet normals: for each choice S of (rows − 1) columns of B_f
with full rank, ξ is the unit normal of span(B_S) and

    d_S = ½ Σ_{j∉S} |ξᵀ b_j| (f_max,j − f_min,j) − |ξᵀ (F_c − G)|,   F_c = B_f (f_min + f_max)/2,

ACAI = min_S d_S. "Yaw given up" is the same on the [T, L, M] rows. ACAI > 0 (with full
controllability rank, which rotor layouts of this kind have) means hover is controllable.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from hexajax.layout import layout

DEGENERACY_TOL = 1e-9


def force_effectiveness(arm_angles, spin_signs, arm_length, moment_ratio) -> np.ndarray:
    """B_f (4, n): rotor forces [N] → [T [N], L, M, N [N m]]; moment_ratio = d/b [m]."""
    a = np.asarray(arm_angles, float)
    return np.stack(
        [
            np.ones_like(a),
            arm_length * np.sin(a),
            -arm_length * np.cos(a),
            moment_ratio * np.asarray(spin_signs, float),
        ]
    )


def _unit_normal(columns: np.ndarray) -> np.ndarray | None:
    """Unit vector orthogonal to the (rows − 1) columns, or None if they are degenerate."""
    u, s, _ = np.linalg.svd(columns, full_matrices=True)
    if s[-1] < DEGENERACY_TOL * max(s[0], 1.0):
        return None
    return u[:, -1]


def acai(b_f: np.ndarray, f_max: np.ndarray, weight: float, f_min=None) -> float:
    """Available control authority index of the attainable set of B_f over [f_min, f_max] at the
    hover point G = [weight, 0, ...] (same units as B_f · f)."""
    rows, n = b_f.shape
    f_max = np.asarray(f_max, float)
    f_min = np.zeros(n) if f_min is None else np.asarray(f_min, float)
    goal = np.zeros(rows)
    goal[0] = weight
    centre = b_f @ (0.5 * (f_min + f_max)) - goal
    spans = f_max - f_min
    best = math.inf
    for subset in itertools.combinations(range(n), rows - 1):
        xi = _unit_normal(b_f[:, subset])
        if xi is None:
            continue
        others = [j for j in range(n) if j not in subset]
        reach = 0.5 * sum(abs(xi @ b_f[:, j]) * spans[j] for j in others)
        best = min(best, reach - abs(xi @ centre))
    return best


def hover_acai(
    layout_name="PNPNPN",
    mass=1.53,
    arm_length=0.215,
    max_rotor_thrust=None,
    moment_ratio=None,
    health=(1, 1, 1, 1, 1, 1),
    yaw=True,
    gravity=9.81,
    arm_angles=None,
    spin_signs=None,
) -> float:
    """ACAI [N, N m mixed as in Du et al.] of a multirotor in hover. Defaults: the default vehicle
    (K = b Ω_max² = 7.505 N, d/b = 0.016 m)."""
    if arm_angles is None:
        arm_angles, spin_signs = layout(layout_name)
    if max_rotor_thrust is None:
        max_rotor_thrust = 8.54858e-6 * 937.0**2
    if moment_ratio is None:
        moment_ratio = 1.3678e-7 / 8.54858e-6
    b_f = force_effectiveness(arm_angles, spin_signs, arm_length, moment_ratio)
    if not yaw:
        b_f = b_f[:3]
    f_max = np.asarray(health, float) * max_rotor_thrust
    return acai(b_f, f_max, mass * gravity)


def min_thrust_to_weight(health=(1, 1, 1, 1, 1, 1), yaw=True, tol=1e-9, **vehicle) -> float:
    """Smallest T/W (all rotors healthy: n K / m g) at which ACAI > 0, by bisection; inf if no
    thrust is enough (ACAI is non-decreasing in K)."""
    mass, gravity = vehicle.get("mass", 1.53), vehicle.get("gravity", 9.81)
    n = len(health)

    def index(tw):
        k = tw * mass * gravity / n
        return hover_acai(max_rotor_thrust=k, health=health, yaw=yaw, **vehicle)

    lo, hi = 0.0, 100.0
    if index(hi) <= tol:
        return math.inf
    while hi - lo > 1e-7:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if index(mid) > tol else (mid, hi)
    return hi


FEASIBLE_TOL = 1e-9  # ACAI above this: hover is physically possible


def acai_arguments(vehicle) -> dict:
    """The keyword arguments of ``hover_acai`` that describe ``vehicle`` (a VehicleParams). With
    the optional linear curve terms (docs/physics.md §2) the rotor's thrust and torque at
    Ω_max are those of the full curves."""
    v = vehicle
    thrust = float(v.thrust_coeff * v.rotor_speed_max**2)
    ratio = float(v.moment_coeff / v.thrust_coeff)
    if float(v.thrust_coeff_linear) or float(v.moment_coeff_linear):
        top = float(v.rotor_speed_max)
        thrust = float(v.max_rotor_thrust())
        ratio = (float(v.moment_coeff) * top**2 + float(v.moment_coeff_linear) * top) / thrust
    return dict(
        mass=float(vehicle.mass),
        arm_length=float(vehicle.arm_length),
        max_rotor_thrust=thrust,
        moment_ratio=ratio,
        gravity=float(vehicle.gravity),
        arm_angles=np.asarray(vehicle.arm_angles, dtype=float),
        spin_signs=np.asarray(vehicle.spin_signs, dtype=float),
    )


def fault_set_acai(spec: str, vehicle) -> tuple[float, bool]:
    """(ACAI with yaw given up, whether hover is physically possible) of ``vehicle`` once the
    faults of the fault-set string ``spec`` (``hexajax.fault_sets``) have fully developed."""
    from hexajax import fault_sets

    health = fault_sets.final_health(spec, vehicle.n_rotors)
    index = hover_acai(health=health, yaw=False, **acai_arguments(vehicle))
    return float(index), bool(index > FEASIBLE_TOL)


def flown_health(faults, duration: float, n_rotors: int) -> np.ndarray:
    """Rotor thrust capacity η once every fault of a ``Faults`` schedule with its onset inside
    the flight has fully developed (as ``FaultSet.final_health``: a reversed rotor counts 0)."""
    eta = np.ones(n_rotors)
    columns = [
        np.atleast_1d(np.asarray(getattr(faults, name), float))
        for name in ("motor", "onset", "alpha", "offset", "reversed")
    ]
    for motor, onset, alpha, offset, reverse in zip(*columns):
        if onset < duration:
            i = int(motor)
            eta[i] = 0.0 if reverse else max(eta[i] * alpha + offset, 0.0)
    return eta


def thrust_margins(vehicle, faults, duration: float) -> dict:
    """What the vehicle has against the flight's faults (JSON-ready): T/W (all rotors healthy),
    hover throttle Ω_hover / Ω_max, ACAI with yaw given up once the faults have developed, and
    the T/W that would make that ACAI positive (None: no thrust is enough)."""
    args = acai_arguments(vehicle)
    health = flown_health(faults, duration, vehicle.n_rotors)
    index = hover_acai(health=health, yaw=False, **args)
    del args["max_rotor_thrust"]
    needed = min_thrust_to_weight(tuple(health), yaw=False, **args)
    return dict(
        thrust_to_weight=round(float(vehicle.thrust_to_weight()), 4),
        hover_throttle=round(float(vehicle.hover_rotor_speed() / vehicle.rotor_speed_max), 4),
        faults_acai_no_yaw=round(float(index), 6),
        faults_min_thrust_to_weight=round(needed, 4) if math.isfinite(needed) else None,
    )


def thrust_warning(margins: dict) -> str | None:
    """One line when the faults leave hover uncontrollable (``thrust_margins``), else None."""
    if margins["faults_acai_no_yaw"] > FEASIBLE_TOL:
        return None
    need = margins["faults_min_thrust_to_weight"]
    fix = (
        f"needs T/W ≥ {need:.2f}" if need is not None else "no T/W is enough for this rotor layout"
    )
    return (
        f"warning: the faults leave hover uncontrollable (ACAI with yaw given up "
        f"{margins['faults_acai_no_yaw']:.3g} ≤ 0): T/W {margins['thrust_to_weight']:.2f} "
        f"({fix}); a crash says nothing about the controller"
    )
