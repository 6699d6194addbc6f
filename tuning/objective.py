"""The tuning cost: mean over an ensemble of each member's post-fault tracking cost plus
weighted altitude, effort, saturation and crash terms.

Per member (windows of ``tuning.ensemble``: 1 = before the first fault, 2 = after it):

    J = ∫_{t_f}^{T} (e_φ² + e_θ²) dt                       [deg² s]
      + (post-fault time lost to a crash) × 60²               [deg² s]
      + w_nominal    ∫_0^{t_f} (e_φ² + e_θ²) dt             [deg² s]
      + w_altitude   ∫_{t_f}^{T} (h − h_c)² dt               per m² s
      + w_effort     mean_t mean_i (Ω_cmd,i / Ω_max)²         per unit
      + w_saturation fraction of steps at a rotor limit       per unit (no gradient: a count)
      + w_activity   RMS_t,i (ΔΩ_cmd,i / Ω_max) per step       per unit (motor-command activity)
      + w_crash      [½ (share of the post-fault flight lost to a crash)
                      + ½ σ((peak post-fault error − 45°) / 5°)]
      + w_false_alarm  rotors isolated while healthy (controllers with +fdi; no gradient: a
                       count — a +fdi tune's detector stage searches the outer.fdi.* gains,
                       tuning/detector.py)

The members' costs are then aggregated by ``risk`` (``CostWeights.risk``): ``mean``, ``cvar``
(CVaR_α: the mean of the worst ⌈α N⌉ member costs — the tail a mean hides; its gradient
flows through the sort to those members), ``blend`` (``blend`` × mean + (1 − ``blend``) ×
CVaR_α: the tail without giving up the typical member's tracking) or ``excess`` (the mean
excess of the member costs over a bar, E[(J − J_bar)⁺], with J_bar = 2 bar_deg² T_post the
tracking cost of a member flying at ``bar_deg`` RMS on both axes over its post-fault window
T_post: a smooth stand-in for the certificate's pass count, summed over both axes where the
pass rule takes each axis alone. CVaR_α = min_c c + E[(J − c)⁺] / α; this
fixes c at the bar instead of at the α-quantile, so every member over the bar is trained and
none under it).

To that one number the handling term adds

    w_overshoot Σ_{φ,θ} ((median over members of the overshoot − max_overshoot_pct)⁺)²  per %²

where a member's overshoot is how far past the manoeuvre's +5° tilt steps it went before its
fault, in % of the step. The members' median, not each member: a member's peak also holds its
turbulence and sensor noise, and the damping the bound asks for is the loop's (the verdict
reads it off the handling flight in calm air, hexajax/handling.py). Charged member by member,
the harsh-sensing tail stood in for damping: the README's robust tune came out at 8.7 / 1.7 %
overshoot in calm air and a 90.3 % pass rate (docs/robust_tuning.md, "Handling qualities").

A crash ends the error integral early; the time it did not fly is charged at the tilt at which
a flight ends (60°, one axis), so that a crash never costs less than flying on with any error
short of it (without this, gains that crash at once beat gains that survive a rotor failure
with large errors: on the Typhoon H480 a CMA-ES search found such gains, docs/px4.md). The
crash term is bounded by w_crash. Its first half is flat in the gains (a crash time has no
useful derivative); its second half is smooth and pushes the peak error away from the 60° tilt
at which a flight ends.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

from hexajax.ensemble import POST_FAULT, PRE_FAULT
from hexajax.fields import declared, specs
from hexajax.metrics import TILT_LIMIT_DEG, for_cost
from hexajax.metrics import overshoot_pct as metrics_overshoot
from hexajax.pytree import Scalar, pytree_dataclass, static_field
from hexajax.rollout import ensemble_rollout
from hexajax.vehicle import VehicleParams
from tuning import chunks

if TYPE_CHECKING:
    from hexajax.control.protocol import AttitudeController
    from tuning.ensemble import Ensemble
    from tuning.params import GainSpace

CRASH_SOFT_DEG = 45.0
CRASH_SOFT_WIDTH_DEG = 5.0
PRE, POST = PRE_FAULT, POST_FAULT  # metric windows of the ensembles (hexajax.ensemble)


def _weight(default: float, term: str):
    return declared(default, 0.0, doc=f"deg² s per unit of {term}")


@dataclasses.dataclass(frozen=True)
class CostWeights:
    """The cost's weights (``[weights]`` of a tune config, each >= 0, in deg² s per unit of its
    term) and how member costs become one number (``[objective]``: ``ObjectiveTable``)."""

    nominal: float = _weight(0.0, "fault-free tracking")
    # Per %² of the members' median fault-free overshoot beyond max_overshoot_pct ([objective]);
    # an envelope tune's default is ROBUST_WEIGHTS' (tuning/config.py).
    overshoot: float = _weight(
        0.0,
        "squared median fault-free overshoot beyond max_overshoot_pct [%²] (an envelope tune: 10)",
    )
    altitude: float = _weight(10.0, "altitude error")
    effort: float = _weight(0.0, "rotor effort")
    saturation: float = _weight(0.0, "time at a rotor limit")
    # 100 deg² s per unit of RMS command change: the paper's gains fly the quick test split at
    # an activity of about 0.01 without sensors, so the term is ~1 deg² s until noise makes the
    # rotor commands swing (experiments/sensor_tradeoff.py scans this weight).
    activity: float = _weight(100.0, "RMS rotor command change")
    crash: float = _weight(500.0, "a crashed member")
    # A healthy rotor switched off costs the flight its margin (deg² s per false alarm).
    false_alarm: float = _weight(200.0, "a false isolation (+fdi)")
    # How member costs become one number (module docstring); not weights, read from [objective].
    risk: str = "mean"
    alpha: float = 0.2  # CVaR level: the worst share of members
    blend: float = 0.5  # share of the mean in "blend"
    bar_deg: float = 4.0  # "excess": the RMS whose tracking cost is the bar (deg, both axes)
    max_overshoot_pct: float = 0.0  # the overshoot term's bound (0: no term)

    def weighting(self) -> Weighting:
        """These weights as the compiled cost reads them (``Weighting``)."""
        mean, tail, excess = {
            "mean": (1.0, 0.0, 0.0),
            "cvar": (0.0, 1.0, 0.0),
            "blend": (self.blend, 1.0 - self.blend, 0.0),
            "excess": (0.0, 0.0, 1.0),
        }[self.risk]
        return Weighting(
            **{name: float(getattr(self, name)) for name in TERM_WEIGHTS},
            overshoot=float(self.overshoot) if self.max_overshoot_pct else 0.0,
            max_overshoot_pct=float(self.max_overshoot_pct),
            bar_deg=float(self.bar_deg),
            mean_share=mean,
            tail_share=tail,
            excess_share=excess,
            alpha=float(self.alpha),
        )


# The weights of member_costs' terms, each × its term.
TERM_WEIGHTS = ("nominal", "altitude", "effort", "saturation", "activity", "crash", "false_alarm")


@pytree_dataclass
class Weighting:
    """``CostWeights`` as the compiled cost reads them: every weight, the bounds and the risk
    measure as the shares of the mean, the CVaR and the mean excess in the aggregate (mean:
    1, 0, 0; blend: b, 1 − b, 0) are traced, so that one compiled gradient serves any weights
    and any risk measure (a notebook comparing "mean" and "cvar" compiles the rollout's
    gradient once). The CVaR level stays static: the count of worst members is a shape.
    Python floats: weakly typed, they leave a float32 cost float32. A zero share or weight
    adds 0 × a finite term (``for_cost``: windows not flown count 0), the value unchanged."""

    nominal: Scalar
    altitude: Scalar
    effort: Scalar
    saturation: Scalar
    activity: Scalar
    crash: Scalar
    false_alarm: Scalar
    overshoot: Scalar  # 0 without a bound
    max_overshoot_pct: Scalar
    bar_deg: Scalar
    mean_share: Scalar
    tail_share: Scalar
    excess_share: Scalar
    alpha: float = static_field()


def as_weighting(weights: CostWeights | Weighting) -> Weighting:
    return weights.weighting() if isinstance(weights, CostWeights) else weights


RISKS = ("mean", "cvar", "blend", "excess")
WEIGHT_NAMES = tuple(specs(CostWeights))


def overshoot_pct(metrics):
    """(..., 2) fault-free overshoot [%] of roll and pitch per member: the furthest past its
    +5° tilt steps (CommandSchedule.step_manoeuvre) the attitude went before the first fault,
    in % of the step; 0 for a manoeuvre without tilt steps."""
    return metrics_overshoot(metrics, PRE)


def overshoot_excess(metrics, bound_pct: Scalar):
    """Σ over roll and pitch of ((the members' median overshoot − bound)⁺)² [%²] of stacked
    (``for_cost``) Metrics (N members)."""
    median = jnp.median(overshoot_pct(metrics), axis=-2)
    return jnp.sum(jnp.maximum(median - bound_pct, 0.0) ** 2, axis=-1)


def cvar(costs, alpha: float):
    """Mean of the worst ⌈alpha · N⌉ of (N,) costs (N static)."""
    n = costs.shape[-1]
    k = max(1, min(n, math.ceil(alpha * n - 1e-9)))  # 0.07 × 100 is 7, not 8
    return jnp.mean(jnp.sort(costs, axis=-1)[..., n - k :], axis=-1)


def aggregate(costs, weights: CostWeights | Weighting, bars=None):
    """The ensemble's cost from its (N,) member costs, by ``weights.risk`` (``excess``: over
    the (N,) ``bars``, ``member_bars``)."""
    if bars is None and not (isinstance(weights, CostWeights) and weights.risk != "excess"):
        # A Weighting's excess share is traced: whether it is 0 cannot be read here.
        raise ValueError('risk "excess" (or a Weighting) needs the members\' bars (member_bars)')
    w = as_weighting(weights)
    excess = 0.0 if bars is None else jnp.mean(jnp.maximum(costs - bars, 0.0), axis=-1)
    return (
        w.mean_share * jnp.mean(costs, axis=-1)
        + w.tail_share * cvar(costs, w.alpha)
        + w.excess_share * excess
    )


def member_bars(metrics, weights: CostWeights | Weighting):
    """(N,) costs of a member tracking at ``weights.bar_deg`` RMS on both axes after its fault."""
    post_length = metrics.t_end[..., POST] - metrics.t_start[..., POST]  # flown or not: finite
    return 2.0 * weights.bar_deg**2 * post_length


def score(metrics, weights: CostWeights | Weighting):
    """(aggregate cost, (N,) member costs) of stacked Metrics of a tuning ensemble."""
    w = as_weighting(weights)
    costs = member_costs(metrics, w)
    value = aggregate(costs, w, member_bars(metrics, w))
    value = value + w.overshoot * overshoot_excess(for_cost(metrics), w.max_overshoot_pct)
    return value, costs


def member_costs(metrics, weights: CostWeights | Weighting):
    """(N,) costs of stacked Metrics of a tuning ensemble."""
    metrics = for_cost(metrics)  # a window not flown counts 0, never NaN: the crash terms price it
    tracking = metrics.tracking_cost_deg2s[..., POST]
    nominal = metrics.tracking_cost_deg2s[..., PRE]
    post_length = metrics.t_end[..., POST] - metrics.t_start[..., POST]
    altitude = metrics.altitude_rms_m[..., POST] ** 2 * post_length
    lost = jnp.where(
        metrics.crashed,
        jnp.clip(metrics.t_end[..., POST] - metrics.crash_time_s, 0.0, None) / post_length,
        0.0,
    )
    peak = jnp.maximum(metrics.roll_max_abs_deg[..., POST], metrics.pitch_max_abs_deg[..., POST])
    soft = jax.nn.sigmoid((peak - CRASH_SOFT_DEG) / CRASH_SOFT_WIDTH_DEG)
    held = lost * post_length * TILT_LIMIT_DEG**2  # the lost time at the crash tilt
    return (
        tracking
        + held
        + weights.nominal * nominal
        + weights.altitude * altitude
        + weights.effort * metrics.control_effort[..., 0]
        + weights.saturation * metrics.saturated_fraction[..., 0]
        + weights.activity * metrics.motor_activity[..., 0]
        + weights.crash * 0.5 * (lost + soft)
        + weights.false_alarm * metrics.fdi_false_alarms
    )


GRADIENT_MODES = ("auto", "reverse", "forward")
# "auto": forward mode up to this many scalars, reverse beyond. Measured on the quick preset
# (20 members × 600 steps, 2-core CPU): reverse 0.174 s per gradient, forward with 6 tangents
# 0.252 s (≈ 1.9 forward passes per tangent on top of one), so the crossover is near 4.
FORWARD_MAX_PARAMS = 3


def _mean_cost(
    z, controller, vehicle, scenario, keys, space, weights, smoothing, remat, per_member=False
):
    gains = space.to_gains(z, controller.gains, jnp.asarray(vehicle.inertia))
    scenario = space.with_sensors(z, scenario)
    controller = dataclasses.replace(controller, gains=gains)
    batched: tuple[str, ...] = ("key", "scenario")
    if per_member:
        # Each member flies its own copy of the gains: reverse mode then accumulates each
        # member's gain cotangent on its own (sharded) member and sums them once, at the
        # broadcast, instead of reducing across the members at every time step.
        n = keys.shape[0]
        controller = jax.tree.map(lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x)), controller)
        batched += ("controller",)
    metrics = ensemble_rollout(
        vehicle, controller, scenario, keys, batched=batched, remat=remat, smoothing=smoothing
    )
    value, costs = score(metrics, weights)
    return value, (costs, metrics)


_score = jax.jit(score)


def evaluate_fixed(controller, vehicle, scenario, keys, weights: CostWeights, chunk: int = 0):
    """(aggregate cost, member costs (N,), metrics) as NumPy of ``controller`` as given, flown
    through the one compiled flight of tuning/chunks.py (``chunk`` members per call)."""
    metrics = chunks.fly(controller, vehicle, scenario, keys, chunk)
    value, costs = _score(metrics, as_weighting(weights))
    return np.asarray(value), np.asarray(costs), metrics


def evaluate_members(controller, vehicle, ens, weights: CostWeights = CostWeights(), chunk=0):
    """(member costs (N,), metrics) as NumPy of ``controller`` as given over ensemble ``ens``."""
    _, costs, metrics = evaluate_fixed(controller, vehicle, ens.scenario, ens.keys, weights, chunk)
    return costs, metrics


_STATIC = ("space", "smoothing", "remat", "per_member")
_reverse = jax.jit(jax.value_and_grad(_mean_cost, has_aux=True), static_argnames=_STATIC)


@functools.partial(jax.jit, static_argnames=_STATIC)
def _forward(z, *args, space, weights, smoothing, remat, per_member):
    """Value and gradient by one jvp per parameter (vmapped): cheap for few parameters."""
    flat = space.flatten(z)
    settings = dict(
        space=space, weights=weights, smoothing=smoothing, remat=remat, per_member=per_member
    )

    def f(x):
        return _mean_cost(space.unflatten(x), *args, **settings)[0]

    basis = jnp.eye(flat.shape[0], dtype=flat.dtype)
    values, slopes = jax.vmap(lambda t: jax.jvp(f, (flat,), (t,)))(basis)
    return values[0], space.unflatten(slopes)


@functools.partial(jax.jit, static_argnames=_STATIC)
def _population(zs, *args, space, weights, smoothing, remat, per_member):
    """Mean cost of each of P candidates (z leaves with a leading axis P) in one call."""
    settings = dict(
        space=space, weights=weights, smoothing=smoothing, remat=remat, per_member=per_member
    )
    return jax.vmap(lambda z: _mean_cost(z, *args, **settings)[0])(zs)


@dataclasses.dataclass(frozen=True)
class Objective:
    """J(z) over one ensemble: z → gains (``space``) → controller → rollouts → mean cost.

    ``smoothing`` > 0 smooths the allocator's rotor limits (optimisation only); ``remat``
    bounds the memory of reverse-mode gradients. All evaluations of objectives with the same
    static settings and ensemble size share one compiled function; every forward evaluation
    (``evaluate``, ``cost``, ``evaluate_controller``) flies ``chunk`` members per call through
    the one compiled flight of tuning/chunks.py (0: the ensemble in one call).
    """

    space: GainSpace
    controller: AttitudeController  # the controller whose gains are the base for the free ones
    vehicle: VehicleParams
    ensemble: Ensemble
    weights: CostWeights = CostWeights()
    smoothing: float = 0.0
    remat: bool = True
    per_member: bool = False  # each member its own copy of the gains (see _mean_cost)
    chunk: int = 0  # members per forward call (tuning/chunks.py)

    def _args(self):
        return (self.controller, self.vehicle, self.ensemble.scenario, self.ensemble.keys)

    def _static(self, smooth=True):
        return dict(
            space=self.space,
            weights=self.weights.weighting(),  # traced: one compile for any weights
            smoothing=self.smoothing if smooth else 0.0,
            remat=self.remat,
            per_member=self.per_member,
        )

    def controller_for(self, z):
        return dataclasses.replace(
            self.controller, gains=self.space.to_gains(z, self.controller.gains)
        )

    def evaluate(self, z):
        """(aggregate cost, member costs (N,), metrics) with the real (unsmoothed) model, as
        host arrays (gathered from every process when the members are sharded)."""
        scenario = self.space.with_sensors(z, self.ensemble.scenario)
        return evaluate_fixed(
            self.controller_for(z),
            self.vehicle,
            scenario,
            self.ensemble.keys,
            self.weights,
            self.chunk,
        )

    def cost(self, z) -> float:
        """The aggregate cost alone with the real model (the search loop's validation)."""
        return float(self.evaluate(z)[0])

    def evaluate_controller(self, controller):
        """(mean cost, member costs (N,), metrics) of ``controller`` as given — any gains, no
        tuning bounds (the paper's PID integral gain 0, a design outside the search space)."""
        ens = self.ensemble
        return evaluate_fixed(
            controller, self.vehicle, ens.scenario, ens.keys, self.weights, self.chunk
        )

    def __call__(self, z):
        """Mean cost as optimised (smoothed limits if ``smoothing`` > 0); traceable."""
        return _mean_cost(z, *self._args(), **self._static())[0]

    def value_and_grad(self, z, mode: str = "auto"):
        """(cost, gradient dict) as optimised; mode forward/reverse/auto (by parameter count)."""
        if mode not in GRADIENT_MODES:
            raise ValueError(f"gradient: unknown {mode!r}; allowed: {', '.join(GRADIENT_MODES)}")
        if mode == "auto":
            mode = "forward" if self.space.size <= FORWARD_MAX_PARAMS else "reverse"
        if mode == "forward":
            return _forward(z, *self._args(), **self._static())
        (value, _), grad = _reverse(z, *self._args(), **self._static())
        return value, grad

    def population(self, zs):
        """(P,) mean costs with the real model for P candidates (leading axis on z leaves)."""
        return _population(zs, *self._args(), **self._static(smooth=False))
