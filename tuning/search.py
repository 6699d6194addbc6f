"""Search methods over z: gradient descent with optax, CMA-ES and random search.

Each method is shaped like an optax transformation: a frozen dataclass of settings whose
``init(z0, key)`` and ``step(state, evaluate)`` are pure functions of a state pytree (a
NamedTuple of arrays, its PRNG key included). ``evaluate`` is given, not held: a gradient
method's ``(cost, gradient)`` of a point, a population method's costs of λ candidates
(``evaluates`` says which). So one step serves a tune's training ensemble, each min–max round's
(tuning/minmax.py) and, vmapped, every variant of a ``--batch`` tune at once (tuning/batch.py);
a checkpoint of the state is exact (tuning/checkpoint.py writes any state pytree) and a resumed
run repeats an uninterrupted one bit for bit.

Budgets are counted in rollouts of the training ensemble: a gradient step costs one rollout per
member (forward and backward pass), a population of λ candidates λ rollouts per member.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any, ClassVar, Literal, NamedTuple, TypeVar

import jax
import jax.numpy as jnp
import optax

from tuning.cmaes import CMAES, CMAState
from tuning.params import GainSpace

OPTIMIZERS = {"adam": optax.adam, "adamw": optax.adamw, "sgd": optax.sgd, "rmsprop": optax.rmsprop}
MAX_ITERATIONS = 100_000  # steps of a search at most (and of any count of steps in its config)
RANDOM_Z_RANGE = 3.0  # random search: z ~ U(−3, 3), i.e. σ(z) ∈ [0.05, 0.95] of each log-range


@functools.lru_cache(maxsize=8)
def make_optimizer(name: str, learning_rate: float, clip_norm: float, steps: int):
    """optax chain: clip the global gradient norm, then ``name`` (adam, adamw, sgd, rmsprop)
    with a cosine learning-rate decay from ``learning_rate`` to a tenth of it over ``steps``.
    One chain per setting, so a method that holds it hashes alike between calls and the
    compiled step that takes it as a static argument is shared (tuning/batch.py)."""
    schedule = optax.cosine_decay_schedule(learning_rate, max(steps, 1), alpha=0.1)
    return optax.chain(optax.clip_by_global_norm(clip_norm), OPTIMIZERS[name](schedule))


def gradient_step(opt, opt_state, z, value, grad):
    """One optax update, a pure function of arrays (so a ``--batch`` tune vmaps this same step
    over its variants, tuning/batch.py): a non-finite value or gradient leaves z and the state
    as they were.

    Returns (z, opt_state, accepted)."""
    ok = jnp.isfinite(value)
    for g in jax.tree.leaves(grad):
        ok = ok & jnp.all(jnp.isfinite(g))
    updates, new_state = opt.update(grad, opt_state, z)
    new_z = optax.apply_updates(z, updates)

    def keep(new, old):
        return jax.tree.map(lambda a, b: jnp.where(ok, a, b), new, old)

    return keep(new_z, z), keep(new_state, opt_state), ok


# A population method's arithmetic around ``evaluate`` is jitted with the method static (its
# settings are hashable): a single tune, which calls ``step`` eagerly, would otherwise run it op
# by op (and CMA-ES compile a power per generation).
_jit_method = functools.partial(jax.jit, static_argnums=0)

Evaluates = Literal["gradient", "population"]
Info = dict[str, jax.Array]  # train_cost and grad_norm (nan for populations) of the step


class GradientState(NamedTuple):
    z: jax.Array  # (n,) flat coordinates
    opt_state: Any  # optax's state pytree
    rejected: jax.Array  # steps refused: a non-finite cost or gradient (int32)


@dataclasses.dataclass(frozen=True)
class GradientMethod:
    """optax descent on the training cost (gradients through the rollouts); ``evaluate(z)`` is
    (cost, gradient) at the z dict."""

    space: GainSpace
    opt: optax.GradientTransformation
    name: ClassVar[str] = "adam"
    evaluates: ClassVar[Evaluates] = "gradient"

    def init(self, z0: jax.Array, key: jax.Array | None = None) -> GradientState:
        z0 = jnp.asarray(z0)
        return GradientState(z0, self.opt.init(self.space.unflatten(z0)), jnp.int32(0))

    def step(self, state: GradientState, evaluate: Callable) -> tuple[GradientState, Info]:
        """One gradient step; info: the cost at the current z (before the step) and |∇|."""
        # Eager in a single tune: the op-by-op update (~9 ms) is ~1.5 % of a quick-preset step
        # (~575 ms on 2 cores); the batch's vmapped step is jitted whole.
        z = self.space.unflatten(state.z)
        value, grad = evaluate(z)
        z_new, opt_state, ok = gradient_step(self.opt, state.opt_state, z, value, grad)
        rejected = state.rejected + jnp.where(ok, 0, 1).astype(jnp.int32)
        grad_norm = jnp.sqrt(sum(jnp.sum(jnp.square(g)) for g in jax.tree.leaves(grad)))
        new = GradientState(self.space.flatten(z_new), opt_state, rejected)
        return new, dict(train_cost=value, grad_norm=grad_norm)

    def rollouts_per_step(self, members: int) -> int:
        return members

    @staticmethod
    def current(state: GradientState) -> jax.Array:
        return state.z


class RandomState(NamedTuple):
    best_train: jax.Array  # the lowest training cost seen (+inf before the first population)
    best_z: jax.Array  # (n,) where
    key: jax.Array  # PRNG key of the next population
    first: jax.Array  # no population drawn yet: the start is the first one's first candidate


class CMAESState(NamedTuple):
    best_train: jax.Array
    best_z: jax.Array
    key: jax.Array
    cma: CMAState  # the search distribution


PopulationState = TypeVar("PopulationState", RandomState, CMAESState)


def _keep_best(state: PopulationState, x, costs) -> tuple[PopulationState, Info]:
    """``state`` with the best of candidates ``x`` (λ, n) at ``costs`` (λ,) kept when better
    than the best so far; a non-finite cost is never best."""
    costs = jnp.where(jnp.isfinite(costs), costs, jnp.inf)
    i = jnp.argmin(costs)
    better = costs[i] < state.best_train
    best_train = jnp.where(better, costs[i], state.best_train)
    best_z = jnp.where(better, x[i], state.best_z)
    info = dict(train_cost=best_train, grad_norm=jnp.nan, population_best=costs[i])
    return state._replace(best_train=best_train, best_z=best_z), info


def _population_init(z0, key) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(best_train, best_z, key) of a population search from ``z0``."""
    z0 = jnp.asarray(z0)
    return jnp.asarray(jnp.inf, z0.dtype), z0, key


@dataclasses.dataclass(frozen=True)
class CMAESMethod:
    """CMA-ES (tuning/cmaes.py) over z from the start, step size ``sigma0``; ``evaluate(zs)``
    is the (λ,) costs of the z dict of λ candidates."""

    space: GainSpace
    sigma0: float = 0.5
    popsize: int = 0
    name: ClassVar[str] = "cmaes"
    evaluates: ClassVar[Evaluates] = "population"

    @functools.cached_property
    def strategy(self) -> CMAES:
        return CMAES(self.space.size, self.popsize)

    def init(self, z0: jax.Array, key: jax.Array) -> CMAESState:
        best_train, best_z, key = _population_init(z0, key)
        return CMAESState(best_train, best_z, key, self.strategy.init(best_z, self.sigma0))

    def step(self, state: CMAESState, evaluate: Callable) -> tuple[CMAESState, Info]:
        x = self._ask(state)
        return self._tell(state, x, evaluate(self.space.unflatten(x)))

    @_jit_method
    def _ask(self, state: CMAESState) -> jax.Array:
        return self.strategy.ask(state.cma, jax.random.split(state.key)[1])

    @_jit_method
    def _tell(self, state: CMAESState, x, costs) -> tuple[CMAESState, Info]:
        state, info = _keep_best(state, x, costs)
        key = jax.random.split(state.key)[0]
        return state._replace(key=key, cma=self.strategy.tell(state.cma, x, costs)), info

    def rollouts_per_step(self, members: int) -> int:
        return self.strategy.lam * members

    @staticmethod
    def current(state: CMAESState) -> jax.Array:
        return state.best_z


@dataclasses.dataclass(frozen=True)
class RandomMethod:
    """Random search: the start, then z uniform in [−3, 3] per coordinate (log-uniform gains
    over 90 % of each bounded log-range), λ candidates per step."""

    space: GainSpace
    popsize: int
    name: ClassVar[str] = "random"
    evaluates: ClassVar[Evaluates] = "population"

    def init(self, z0: jax.Array, key: jax.Array) -> RandomState:
        return RandomState(*_population_init(z0, key), first=jnp.bool_(True))

    def step(self, state: RandomState, evaluate: Callable) -> tuple[RandomState, Info]:
        x = self._draw(state)
        return self._keep(state, x, evaluate(self.space.unflatten(x)))

    @_jit_method
    def _draw(self, state: RandomState) -> jax.Array:
        shape = (self.popsize, self.space.size)
        draw = jax.random.split(state.key)[1]
        x = jax.random.uniform(draw, shape, state.best_z.dtype, -RANDOM_Z_RANGE, RANDOM_Z_RANGE)
        return x.at[0].set(jnp.where(state.first, state.best_z, x[0]))

    @_jit_method
    def _keep(self, state: RandomState, x, costs) -> tuple[RandomState, Info]:
        state, info = _keep_best(state, x, costs)
        return state._replace(key=jax.random.split(state.key)[0], first=jnp.bool_(False)), info

    def rollouts_per_step(self, members: int) -> int:
        return self.popsize * members

    @staticmethod
    def current(state: RandomState) -> jax.Array:
        return state.best_z


Method = GradientMethod | CMAESMethod | RandomMethod
