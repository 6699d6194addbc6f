"""Stage 2, output error: gradients through the differentiable open-loop model
(``hexajax.identify.model.predict``) over many short windows of the logged commands (multiple
shooting: each window starts from its measured gyro), vmapped; optax's Adam on a Huber loss in
the bounded coordinates, then Gauss–Newton steps to the minimum.

Uncertainty: the sandwich (cluster-robust) covariance ``A⁻¹ B A⁻¹`` with ``A = JᵀJ`` and
``B = Σ_w J_wᵀ r_w r_wᵀ J_w`` summed over windows, so that residuals correlated within a window
(1 kHz samples are) do not shrink the standard errors. A parameter whose relative standard
error exceeds ``UNEXCITED`` is not excited by the log: it is held at its prior and the rest is
fitted again.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax

from hexajax import interrupt
from hexajax.identify import model
from hexajax.identify.data import Windows
from hexajax.vehicle import VehicleParams

ADAM_STEPS = 50  # Adam brings the fit into Gauss–Newton's basin: 50 steps end at the loss 100 did
ADAM_RATE = 0.05
GAUSS_NEWTON_STEPS = 6
# A step that lowers the loss by less than this fraction ends the Gauss–Newton steps: each costs
# a Jacobian (the fit's dearest call), and steps past it do not move the held-out figures.
GAUSS_NEWTON_RTOL = 1e-4
HUBER_DELTA = 3.0  # [σ] residuals beyond it count linearly (a spike, a touch of the ground)
UNEXCITED = 0.5  # relative standard error above which a parameter is held at its prior
ABSOLUTE_UNEXCITED = 0.25  # the same for parameters without a scale (biases, f, idle, health): a
# standard error above this fraction of the range
# A decision within this factor of its threshold is marginal: on the Crazyflie logs the spin-down
# ratio's flipped between fitted and held across runs (docs/identification.md), so the report
# says which decisions a longer log, or the machine's round-off, could turn.
MARGINAL = 1.5


@dataclasses.dataclass
class Problem:
    """What the fit needs: the base vehicle, the fixed values, which names are free, bounds."""

    base: VehicleParams
    values: dict  # name -> value (the start, and the value of every held name)
    free: list[str]  # every name that z carries (one compile for every round)
    bounds: dict  # name -> (lo, hi)
    dt: float
    preroll: int
    scales: np.ndarray  # (3 + 3 + 3 + n_rpm,) channel scales: gyro, ω̇, accel, rpm
    mask: np.ndarray | None = None  # (len(free),) 1 where fitted, 0 where held at its value

    def theta(self, z) -> dict:
        theta = {k: jnp.asarray(v) for k, v in self.values.items()}
        for i, k in enumerate(self.free):
            theta[k] = model.from_z(k, z[i], *self.bounds[k])
        return model.fix_gauge(theta, self.base.n_rotors)

    def z0(self) -> np.ndarray:
        return np.array([model.to_z(k, self.values[k], *self.bounds[k]) for k in self.free])


def residuals(problem: Problem, z, w: Windows):
    """(windows, L, channels) scaled residuals: gyro (its change since the window's start),
    angular acceleration, specific force, rotor speed where logged."""
    return residuals_at(problem, problem.theta(z), w)


def residuals_at(problem: Problem, theta: dict, w: Windows):
    """``residuals`` at the parameter values ``theta``."""

    def one(command, gyro, velocity):
        win = model.Window(command, gyro[0], velocity)
        return model.predict(theta, problem.base, win, problem.dt, problem.preroll)

    gyro, dot, accel, spins = jax.vmap(one)(w.command, w.gyro, w.velocity)
    parts = [gyro - w.gyro, dot - w.omega_dot, accel - w.accel]
    if w.rpm is not None:
        parts.append(spins - w.rpm)
    return jnp.concatenate(parts, axis=-1) / jnp.asarray(problem.scales)[None, None, :]


def _huber(r):
    return optax.huber_loss(r, delta=HUBER_DELTA)


def _loss_of(flat_residuals):
    return jnp.mean(_huber(flat_residuals))


class Compiled:
    """The loss, its gradient and the residuals' Jacobian of one problem's shapes, compiled
    once for every round of the fit (held names differ only in the mask); the residuals at any
    parameter values of any windows (held-out ones too) through the same compiled model."""

    def __init__(self, problem: Problem, w: Windows):
        wj = jax.tree.map(jnp.asarray, w)
        base = dataclasses.replace(problem, values=dict(problem.values))

        def flat(z):
            return residuals(base, z, wj).reshape(-1)

        self.grad = jax.jit(jax.value_and_grad(lambda z: _loss_of(flat(z))))
        self.jac = jax.jit(jax.jacfwd(flat))
        self._theta = jax.jit(base.theta)
        self._at = jax.jit(lambda theta, w: residuals_at(base, theta, w))
        self._windows = wj
        self.scales = np.asarray(problem.scales)
        self.base = problem.base
        self.windows = w.count
        self._dtype = jnp.asarray(problem.z0()).dtype  # theta's (a weak type would recompile)

    def flat(self, z):
        """The fit windows' scaled residuals at ``z``, flat."""
        return self._at(self._theta(z), self._windows).reshape(-1)

    def loss(self, z):
        return _loss_of(self.flat(z))

    def residuals_at(self, theta: dict, w: Windows) -> np.ndarray:
        """(windows, L, channels) residuals of ``w`` in the channels' units at ``theta``, in
        batches of the fit's window count (the last padded with its last window), so that no
        other count is compiled."""
        theta = {k: jnp.asarray(v, self._dtype) for k, v in theta.items()}
        n, out = self.windows, []
        for i in range(0, w.count, n):
            part = jax.tree.map(lambda x, i=i: _padded(x[i : i + n], n), w)
            out.append(np.asarray(self._at(theta, part))[: min(n, w.count - i)])
        return np.concatenate(out) * self.scales


def _padded(x: np.ndarray, n: int) -> np.ndarray:
    """``x`` to ``n`` rows along its first axis, its last row repeated."""
    return np.concatenate([x, np.repeat(x[-1:], n - len(x), 0)])


def fit(
    problem: Problem,
    compiled: Compiled,
    z0,
    progress: Callable[[str], None] = lambda _: None,
    adam: bool = True,
):
    """The values at the minimum (bounded coordinates; held entries of ``problem.mask`` stay at
    ``z0``) and the final loss."""
    mask = jnp.asarray(problem.mask)
    loss, grad = compiled.loss, compiled.grad
    opt = optax.adam(ADAM_RATE)
    z = jnp.asarray(z0)
    state = opt.init(z)
    for step in range(ADAM_STEPS if adam else 0):
        interrupt.check()  # a safe point every step: nothing is written before the end
        value, g = grad(z)
        # a window that diverges does not poison the step; held names do not move
        g = jnp.where(jnp.isfinite(g), g, 0.0) * mask
        updates, state = opt.update(g, state)
        z = optax.apply_updates(z, updates)
        if step % 25 == 0:
            progress(f"output error: Adam step {step}/{ADAM_STEPS}, loss {float(value):.4g}")
    z = gauss_newton(compiled, z, mask, progress)
    return np.asarray(z), float(loss(z))


def gauss_newton(compiled: Compiled, z, mask, progress):
    """Levenberg–Marquardt steps on the Huber-weighted residuals (IRLS), from Adam's end; held
    names (mask 0) keep their value."""
    loss = compiled.loss
    value, damping = float(loss(z)), 1e-3
    keep = np.flatnonzero(np.asarray(mask) > 0)
    for step in range(GAUSS_NEWTON_STEPS):
        interrupt.check()
        r, j = compiled.flat(z), compiled.jac(z)[:, keep]
        weight = jnp.minimum(1.0, HUBER_DELTA / jnp.maximum(jnp.abs(r), 1e-12))
        a = (j * weight[:, None]).T @ j
        b = (j * weight[:, None]).T @ r
        while damping < 1e6:
            step_kept = jnp.linalg.solve(a + damping * jnp.diag(jnp.diag(a) + 1e-12), -b)
            dz = jnp.zeros_like(z).at[keep].set(step_kept)
            trial = float(loss(z + dz))
            if np.isfinite(trial) and trial < value:
                converged = value - trial < GAUSS_NEWTON_RTOL * value
                z, value, damping = z + dz, trial, max(damping / 3.0, 1e-7)
                break
            damping *= 4.0
        else:
            break
        progress(f"output error: Gauss-Newton step {step + 1}, loss {value:.4g}")
        if converged:
            break
    return z


def _unit(name: str, value: float) -> float:
    """The unit step of ``name`` in the covariance: its value (relative), else its range."""
    p = model.declaration(name)
    return max(abs(value), 1e-30) if p.relative else p.hi - p.lo


def covariance(problem: Problem, compiled: Compiled, z) -> np.ndarray:
    """Sandwich covariance of the fitted names (mask 1, in ``problem.free`` order) in their own
    units, from the Gauss–Newton Jacobian (chain rule from the bounded coordinates)."""
    keep = np.flatnonzero(np.asarray(problem.mask) > 0)
    names = [problem.free[i] for i in keep]
    theta = problem.theta(z)
    slope = np.array(
        [
            float(jax.grad(lambda x, k=k: model.from_z(k, x, *problem.bounds[k]))(z[i]))
            for k, i in zip(names, keep)
        ]
    )  # dθ/dz
    units = np.array([_unit(k, float(theta[k])) for k in names])
    r = np.asarray(compiled.flat(z), float).reshape(compiled.windows, -1)
    pinned = np.abs(slope) < 1e-9 * units  # σ(z) saturated: the value sits on a bound
    factor = np.where(pinned, 0.0, units / np.where(pinned, 1.0, slope))
    j = np.asarray(compiled.jac(z), float)[:, keep] * factor  # d r / d(θ / unit)
    j = j.reshape(compiled.windows, -1, len(keep))
    flat = j.reshape(-1, len(keep))
    a_inv = np.linalg.pinv(flat.T @ flat)
    scores = np.einsum("wsp,ws->wp", j, r)
    cov = a_inv @ (scores.T @ scores) @ a_inv * np.outer(units, units)
    cov[pinned, pinned] = np.inf  # a bound, not the data, holds it
    return cov


def fitted(problem: Problem) -> list[str]:
    if problem.mask is None:  # every name is fitted
        return list(problem.free)
    return [k for k, m in zip(problem.free, problem.mask) if m > 0]


def excitation(problem: Problem, values: dict, cov: np.ndarray) -> dict[str, float]:
    """{fitted name: its standard error over the threshold for holding it} (``UNEXCITED`` of
    its value, or ``ABSOLUTE_UNEXCITED`` of its range): above 1 the log does not determine it;
    inf where the standard error is not finite."""
    out = {}
    for i, k in enumerate(fitted(problem)):
        se = float(np.sqrt(max(cov[i, i], 0.0)))
        p = model.declaration(k)
        limit = UNEXCITED * abs(values[k]) if p.relative else ABSOLUTE_UNEXCITED * (p.hi - p.lo)
        out[k] = se / limit if np.isfinite(se) and limit > 0 else np.inf
    return out


def marginal(ratios: dict[str, float], held: set[str]) -> list[str]:
    """One line per decision within ``MARGINAL`` of its threshold: a fitted name whose standard
    error is near the limit for holding it, a held one whose is just above (``ratios``: each
    name's ``excitation`` when it was last decided)."""
    lines = []
    for k, r in ratios.items():
        if k in held and 1.0 < r <= MARGINAL:
            lines.append(
                f"{k}: held with its standard error {r:.2f}× the limit for fitting it, a "
                "marginal decision: a longer or richer log may determine it"
            )
        elif k not in held and 1.0 / MARGINAL < r <= 1.0:
            lines.append(
                f"{k}: fitted with its standard error {r:.0%} of the limit for holding it, a "
                "marginal decision: another log (or round-off) may hold it at its prior"
            )
    return lines
