"""Search methods over z: gradient descent with optax, CMA-ES and random search.

Each method is an explicit state machine on host arrays — ``init`` → repeated ``step`` — whose
state is a flat dict of NumPy arrays and plain numbers, so a checkpoint is exact (npz + JSON,
no pickle) and a resumed run repeats an uninterrupted one bit for bit. A method holds only its
settings: ``step(state, rng, objective)`` is given the objective it descends, so a min–max
search (tuning/run.py) hands it each round's training ensemble without changing the method.

Budgets are counted in rollouts of the training ensemble: a gradient step costs one rollout per
member (forward and backward pass), a population of λ candidates λ rollouts per member.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import optax

from tuning.cmaes import CMAES, CMAState

OPTIMIZERS = {"adam": optax.adam, "adamw": optax.adamw, "sgd": optax.sgd, "rmsprop": optax.rmsprop}
MAX_ITERATIONS = 100_000  # steps of a search at most (and of any count of steps in its config)
RANDOM_Z_RANGE = 3.0  # random search: z ~ U(−3, 3), i.e. σ(z) ∈ [0.05, 0.95] of each log-range


def make_optimizer(name: str, learning_rate: float, clip_norm: float, steps: int):
    """optax chain: clip the global gradient norm, then ``name`` (adam, adamw, sgd, rmsprop)
    with a cosine learning-rate decay from ``learning_rate`` to a tenth of it over ``steps``."""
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


class GradientMethod:
    """optax descent on the training cost (gradients through the rollouts)."""

    name = "adam"

    def __init__(self, space, optimizer, gradient_mode="auto"):
        self.space, self.opt, self.mode = space, optimizer, gradient_mode
        # The optimiser state's structure, fixed by the space (its leaves live in the state).
        leaves, self.treedef = jax.tree.flatten(
            self.opt.init(space.unflatten(np.zeros(space.size)))
        )
        self.n_leaves = len(leaves)

    def init(self, z0: dict, rng) -> dict:
        opt_state = self.opt.init(z0)
        state = dict(z=self.space.flatten(z0), rejected=0)
        state.update({f"opt_{i}": np.asarray(x) for i, x in enumerate(jax.tree.leaves(opt_state))})
        return state

    def _opt_state(self, state):
        leaves = [state[f"opt_{i}"] for i in range(self.n_leaves)]
        return jax.tree.unflatten(self.treedef, leaves)

    def step(self, state: dict, rng, objective) -> tuple[dict, dict]:
        """One gradient step on ``objective``; info: its cost at the current z (before the
        step) and |∇|."""
        z = self.space.unflatten(np.asarray(state["z"]))
        value, grad = objective.value_and_grad(z, self.mode)
        grad_norm = float(np.sqrt(sum(np.sum(np.square(g)) for g in jax.tree.leaves(grad))))
        z_new, opt_state, ok = gradient_step(self.opt, self._opt_state(state), z, value, grad)
        new = dict(
            state,
            z=np.asarray(self.space.flatten(z_new)),
            rejected=state["rejected"] + (0 if bool(ok) else 1),
        )
        new.update({f"opt_{i}": np.asarray(x) for i, x in enumerate(jax.tree.leaves(opt_state))})
        info = dict(train_cost=float(value), grad_norm=grad_norm, evaluated=np.asarray(state["z"]))
        return new, info

    def rollouts_per_step(self, members: int) -> int:
        return members

    @staticmethod
    def current(state):
        return np.asarray(state["z"])


class _PopulationMethod:
    """Shared bookkeeping of population methods: best candidate seen so far on train."""

    def __init__(self, space, popsize: int):
        self.space, self.popsize = space, popsize

    def _evaluate(self, state, x, objective):
        costs = np.asarray(objective.population(self.space.unflatten(x)), dtype=float)
        costs = np.where(np.isfinite(costs), costs, np.inf)
        i = int(np.argmin(costs))
        if costs[i] < state["best_train"]:
            state = dict(state, best_train=float(costs[i]), best_z=x[i].copy())
        return state, costs

    def rollouts_per_step(self, members: int) -> int:
        return self.popsize * members

    @staticmethod
    def current(state):
        return np.asarray(state["best_z"])


class CMAESMethod(_PopulationMethod):
    name = "cmaes"

    def __init__(self, space, sigma0: float = 0.5, popsize: int = 0):
        self.strategy = CMAES(space.size, popsize)
        super().__init__(space, self.strategy.lam)
        self.sigma0 = sigma0

    def init(self, z0: dict, rng) -> dict:
        s = self.strategy.init(self.space.flatten(z0), self.sigma0)
        x0 = np.asarray(self.space.flatten(z0), dtype=float)
        return dict(
            mean=s.mean,
            sigma=s.sigma,
            cov=s.cov,
            path_c=s.path_c,
            path_sigma=s.path_sigma,
            generation=0,
            best_train=math.inf,
            best_z=x0,
        )

    def step(self, state, rng, objective):
        cma = CMAState(
            state["mean"],
            state["sigma"],
            state["cov"],
            state["path_c"],
            state["path_sigma"],
            state["generation"],
        )
        x = self.strategy.ask(cma, rng)
        state, costs = self._evaluate(state, x, objective)
        cma = self.strategy.tell(cma, x, costs)
        state = dict(
            state,
            mean=cma.mean,
            sigma=cma.sigma,
            cov=cma.cov,
            path_c=cma.path_c,
            path_sigma=cma.path_sigma,
            generation=cma.generation,
        )
        return state, dict(
            train_cost=state["best_train"], grad_norm=math.nan, population_best=float(np.min(costs))
        )


class RandomMethod(_PopulationMethod):
    """Random search: the start, then z uniform in [−3, 3] per coordinate (log-uniform gains
    over 90 % of each bounded log-range), λ candidates per step."""

    name = "random"

    def init(self, z0: dict, rng) -> dict:
        return dict(
            best_train=math.inf, best_z=np.asarray(self.space.flatten(z0), dtype=float), first=1
        )

    def step(self, state, rng, objective):
        x = rng.uniform(-RANDOM_Z_RANGE, RANDOM_Z_RANGE, (self.popsize, self.space.size))
        if state["first"]:
            x[0] = state["best_z"]  # the starting gains are one of the candidates
        state, costs = self._evaluate(dict(state, first=0), x, objective)
        return state, dict(
            train_cost=state["best_train"], grad_norm=math.nan, population_best=float(np.min(costs))
        )
