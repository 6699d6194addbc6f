"""Stage 1, equation error: the anchors' method (arplaboratory/data-driven-system-identification,
PX4's data-driven-dynamics), as the start of the output-error fit and as the baseline its
held-out figures are compared with.

1. The motor lag τ and command delay by grid search: each rotor's command through a first-order
   lag; the collective thrust ``m a_z = Σ (c0 + c1 u_f + c2 u_f²)`` by linear least squares; the
   (τ, delay) of the best fit R² wins.
2. Roll and pitch inertia by regressing the measured angular acceleration on the moments of the
   rotors' thrust (``ω̇_x = Σ y_i T_i / I_xx + c``); yaw on ``Σ s_i T_i``, which gives only the
   ratio d / (b I_zz).
3. Rotor effectivenesses by least squares on the stacked force and moment equations.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import optimize, signal

from hexajax import interrupt
from hexajax.identify.data import Prepared, lowpass
from hexajax.vehicle import VehicleParams

TAUS_S = np.geomspace(0.005, 0.25, 30)  # [s] motor time constants tried
DELAYS_S = np.arange(0.0, 0.031, 0.002)  # [s] command-to-thrust delays tried


@dataclasses.dataclass(frozen=True)
class Result:
    """The anchor's estimates and its own predictions on the held-out samples."""

    tau: float
    delay: float
    poly: np.ndarray  # (3,) per-rotor thrust c0 + c1 u + c2 u² [N]
    inertia: np.ndarray  # (3,); [2] is the prior (yaw gives only d / (b I_zz))
    yaw_ratio: float  # d / b [m]
    health: np.ndarray  # (n,)
    r2_thrust: float
    held_pred: dict  # channel -> (measured, predicted) on held-out samples


def _delayed(x: np.ndarray, shift: int) -> np.ndarray:
    """``x`` ``shift`` samples later, its first row held before it."""
    return np.concatenate([np.repeat(x[:1], shift, 0), x[: len(x) - shift]]) if shift else x


def _lagged(u: np.ndarray, dt: float, tau: float, delay: float) -> np.ndarray:
    """Each column of ``u`` delayed by ``delay`` and through a first-order lag ``tau`` (from
    the first command's steady state)."""
    a = np.exp(-dt / tau)
    zi = np.ones((1, u.shape[1])) * u[:1] * a
    lagged = signal.lfilter([1 - a], [1, -a], u, axis=0, zi=zi)[0]
    return _delayed(lagged, int(round(delay / dt)))  # a delay commutes with the lag


def _lstsq(x, y):
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    return coef


def r2(measured: np.ndarray, predicted: np.ndarray) -> float:
    residual = np.sum((measured - predicted) ** 2)
    total = np.sum((measured - measured.mean()) ** 2)
    return float(1.0 - residual / total) if total > 0 else float("nan")


def fit(prepared: list[Prepared], vehicle: VehicleParams) -> Result:
    dt = prepared[0].segment.dt
    m = float(vehicle.mass)
    pos = np.asarray(vehicle.rotor_positions())[:, :2]
    signs = np.asarray(vehicle.spin_signs, float)
    train = np.concatenate([~p.held for p in prepared])
    held = ~train
    force = np.concatenate([p.accel_f[:, 2] for p in prepared]) * m
    dot = np.concatenate([p.omega_dot for p in prepared])

    def features(uf):
        return np.stack([np.full(len(uf), uf.shape[1]), uf.sum(1), (uf**2).sum(1)], -1)

    best = None
    for tau in TAUS_S:
        interrupt.check()
        # filtered once per τ: the delay, a shift, commutes with the lag, the pointwise
        # features and (away from the ends) the low-pass
        lagged = [lowpass(features(_lagged(p.segment.command, dt, tau, 0.0)), dt) for p in prepared]
        for delay in DELAYS_S:
            shift = int(round(delay / dt))
            x = np.concatenate([_delayed(f, shift) for f in lagged])
            coef = _lstsq(x[train], force[train])
            score = r2(force[train], x[train] @ coef)
            if best is None or score > best[0]:
                best = (score, tau, delay, coef)
    assert best is not None  # TAUS_S and DELAYS_S are not empty
    score, tau, delay, poly = best
    uf = np.concatenate([_lagged(p.segment.command, dt, tau, delay) for p in prepared])
    # (m, n) per-rotor thrust [N], low-passed as the measurements are
    thrust = np.concatenate(
        [
            lowpass(poly[0] + poly[1] * u + poly[2] * u**2, dt)
            for u in np.split(uf, np.cumsum([len(p.held) for p in prepared])[:-1])
        ]
    )
    moments = np.stack([thrust @ pos[:, 1], -(thrust @ pos[:, 0]), thrust @ signs], -1)
    inertia = np.asarray(vehicle.inertia, float).copy()
    preds = np.zeros_like(dot)
    yaw_ratio = 0.0
    for axis in range(3):
        x = np.stack([moments[:, axis], np.ones(len(dot))], -1)
        coef = _lstsq(x[train], dot[train, axis])
        preds[:, axis] = x @ coef
        if axis < 2:
            inertia[axis] = 1.0 / coef[0] if coef[0] > 0 else inertia[axis]
        else:
            yaw_ratio = float(coef[0] * inertia[2])  # d / b, with I_zz at its prior
    # Effectiveness: [m a_z, I ω̇_x, I ω̇_y] = Σ h_i [T_i, y_i T_i, −x_i T_i].
    rows = np.concatenate([thrust[train], thrust[train] * pos[:, 1], -thrust[train] * pos[:, 0]])
    rhs = np.concatenate([force[train], inertia[0] * dot[train, 0], inertia[1] * dot[train, 1]])
    health = _lstsq(rows, rhs)
    health = health / np.median(health)
    held_pred = {
        "angular_acceleration_x": (dot[held, 0], preds[held, 0]),
        "angular_acceleration_y": (dot[held, 1], preds[held, 1]),
        "angular_acceleration_z": (dot[held, 2], preds[held, 2]),
        "specific_force_z": (force[held] / m, thrust.sum(1)[held] / m),
    }
    return Result(tau, delay, poly, inertia, yaw_ratio, health, score, held_pred)


def command_map(poly: np.ndarray, u_range: tuple[float, float]) -> tuple[float, float, float]:
    """(T_max [N], idle, f) of the command map (hexajax.identify.model.rotor_command) closest
    to the thrust ``c0 + c1 u + c2 u²`` over the logged ``u_range``: fitted there, not read off
    the coefficients, since a polynomial fitted over a narrow range says little outside it."""
    u = np.linspace(*u_range, 50)
    target = poly[0] + poly[1] * u + poly[2] * u**2

    def residual(p):
        t_max, idle, f = p
        return t_max * (idle**2 + (1 - idle**2) * (f * u * u + (1 - f) * u)) - target

    start = [max(float(poly.sum()), 1e-9), 0.1, 0.9]
    fit = optimize.least_squares(residual, start, bounds=([1e-12, 0.0, 0.0], [np.inf, 0.6, 1.0]))
    t_max, idle, f = (float(x) for x in fit.x)
    return t_max, idle, f
