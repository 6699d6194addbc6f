"""Closed-loop and open-loop rollouts as one ``lax.scan`` over time, and vmapped ensembles.

The step function is built once per (controller kind and options, integrator, scenario length):
nothing inside it branches on configuration. Time is split into blocks of NOISE_BLOCK steps;
each block draws its turbulence noise in one call (deterministic per key and step). Metrics are
streamed in the carry, so ensembles need not record trajectories at all.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from hexajax import kernel
from hexajax.dynamics import State, body_derivative, hub_positions, renormalize, to_body, to_state
from hexajax.dynamics import initial_state as hover_state
from hexajax.faults import healthy, motor_target
from hexajax.integrators import get_integrator
from hexajax.metrics import Metrics
from hexajax.pytree import Leaf, pytree_dataclass, stack  # noqa: F401 (stack: re-exported)
from hexajax.scenario import Scenario
from hexajax.step import NOISE_BLOCK, ClosedLoop, block_noise, sample, turbulent_wind
from hexajax.vehicle import VehicleParams
from hexajax.wind import N_NOISE, Wind, stationary_dryden_state, wind_frame

__all__ = [
    "NOISE_BLOCK",
    "Trajectory",
    "ensemble_rollout",
    "member",
    "simulate",
    "simulate_ensemble",
    "simulate_metrics",
    "simulate_open_loop",
    "stack",
]


@pytree_dataclass
class Trajectory:
    """Samples at t_k = k·decimation·dt (state before step k), shapes (m, ...).

    ``command`` is [altitude, roll, pitch, yaw] (m, 4); ``health`` the fault gain α of each
    rotor (m, n); ``rotor_command`` the controller's rotor speed command [rad/s] at t_k;
    ``euler_read`` the Euler angles the controller read at t_k (the onboard estimate, delayed;
    ``euler`` without a sensor model); ``wind`` the inertial wind (3,) [m/s] applied over step
    k; ``crashed`` whether the flight ended before t_k. ``final_state`` is the state at the end
    of the flight (frozen at the crash).
    """

    t: Leaf
    position: Leaf
    velocity: Leaf
    quaternion: Leaf
    euler: Leaf
    euler_read: Leaf
    body_rates: Leaf
    rotor_speed: Leaf
    rotor_command: Leaf
    wind: Leaf
    command: Leaf
    health: Leaf
    crashed: Leaf
    final_state: State
    metrics: Metrics | None = None


def _run_blocks(step, carry, draw, n_steps, record, remat=False):
    """Scan ``step(carry, noise) -> (carry, sample)`` over n_steps (``sample`` None unless
    ``record``); ``draw(block index, length)`` is the noise of a block of steps. ``remat``:
    reverse-mode differentiation keeps only the carry at block boundaries and recomputes each
    block's steps (memory ∝ blocks + NOISE_BLOCK steps instead of all steps, for about one extra
    forward pass)."""

    def run(carry, index, length):
        return kernel.scan(step, carry, draw(index, length))

    if remat:
        run = jax.checkpoint(run, static_argnums=(2,))

    n_blocks, tail = divmod(n_steps, NOISE_BLOCK)
    carry, samples = jax.lax.scan(
        lambda c, i: run(c, i, NOISE_BLOCK), carry, jnp.arange(n_blocks, dtype=jnp.int32)
    )
    if record:
        samples = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), samples)
    if tail:
        carry, last = run(carry, n_blocks, tail)
        if record:
            samples = jax.tree.map(lambda s, x: jnp.concatenate([s, x]), samples, last)
    return carry, samples


def _rollout(
    vehicle,
    controller,
    scenario: Scenario,
    key,
    integrator,
    decimation,
    record,
    remat=False,
    smoothing=0.0,
):
    loop = ClosedLoop(
        vehicle, controller, scenario, integrator=integrator, record=record, smoothing=smoothing
    )
    key_init, key_noise = jax.random.split(key)
    carry, samples = _run_blocks(
        loop.step,
        loop.init(key_init),
        functools.partial(loop.block, key_noise),
        scenario.n_steps,
        record,
        remat,
    )
    metrics = loop.finish(carry)
    if not record:
        return metrics
    samples = jax.tree.map(lambda x: x[::decimation], samples)
    return Trajectory(**samples, final_state=to_state(carry.body), metrics=metrics)


_STATIC = ("integrator", "decimation", "record")


@functools.partial(jax.jit, static_argnames=_STATIC)
def _simulate_jit(vehicle, controller, scenario, key, integrator, decimation, record):
    return _rollout(vehicle, controller, scenario, key, integrator, decimation, record)


def _default_key(key, wind: Wind, sensors=None):
    """``key``, or key 0 for a flight that draws no noise (calm air, the controllers reading the
    truth). A flight with turbulence or sensor noise must be given its key: a default one
    would fly every such call on the same noise without saying so."""
    if key is not None:
        return key
    noisy = [wind.turbulence_w20]
    if sensors is not None:  # truth is a switch: below 0.5 the controllers read the sensors
        noisy.append(0.5 - sensors.truth)
    try:
        quiet = all(not np.any(np.asarray(x) > 0) for x in noisy)
    except jax.errors.TracerArrayConversionError:  # traced: whether it is noisy is not known
        quiet = False
    if not quiet:
        raise ValueError(
            "key: this flight draws turbulence or sensor noise; pass its PRNG key "
            "(e.g. jax.random.PRNGKey(seed))"
        )
    return jax.random.PRNGKey(0)


def simulate(
    vehicle: VehicleParams,
    controller,
    scenario: Scenario,
    key=None,
    *,
    integrator: str = "rk4",
    decimation: int = 1,
) -> Trajectory:
    """Fly one scenario closed loop. ``key`` (PRNG key) drives the turbulence and the sensor
    noise; it may be left out only for a flight that has neither.

    Returns a Trajectory sampled every ``decimation`` steps with its streamed ``metrics``.
    """
    if decimation < 1:
        raise ValueError(f"decimation: must be ≥ 1, got {decimation}")
    get_integrator(integrator)  # validate before tracing
    return _simulate_jit(
        vehicle,
        controller,
        scenario,
        _default_key(key, scenario.wind, scenario.sensors),
        integrator,
        decimation,
        True,
    )


def simulate_metrics(vehicle, controller, scenario, key=None, *, integrator="rk4") -> Metrics:
    """Fly one scenario and return only the streamed metrics (no trajectory stored)."""
    get_integrator(integrator)
    return _simulate_jit(
        vehicle,
        controller,
        scenario,
        _default_key(key, scenario.wind, scenario.sensors),
        integrator,
        1,
        False,
    )


BATCHABLE = ("vehicle", "controller", "scenario", "key")


def ensemble_rollout(
    vehicle,
    controller,
    scenario,
    keys,
    *,
    batched,
    integrator="rk4",
    record=False,
    decimation=1,
    remat=False,
    smoothing=0.0,
):
    """The traced (not jitted) ensemble rollout behind ``simulate_ensemble``, for use inside a
    caller's own ``jit``/``grad`` (e.g. a tuning loss). ``batched`` is a tuple of argument
    names with a leading member axis. ``remat`` recomputes blocks of steps in the backward pass
    (bounded memory); ``smoothing`` > 0 replaces the allocator's hard rotor limits by smooth
    ones of that relative width (for optimisation only: it changes the model)."""
    axes = tuple(0 if name in batched else None for name in BATCHABLE)
    run = functools.partial(
        _rollout,
        integrator=integrator,
        decimation=decimation,
        record=record,
        remat=remat,
        smoothing=smoothing,
    )
    return jax.vmap(run, in_axes=axes)(vehicle, controller, scenario, keys)


@functools.partial(jax.jit, static_argnames=_STATIC + ("batched",))
def _ensemble_jit(vehicle, controller, scenario, keys, integrator, decimation, record, batched):
    return ensemble_rollout(
        vehicle,
        controller,
        scenario,
        keys,
        batched=batched,
        integrator=integrator,
        record=record,
        decimation=decimation,
    )


def simulate_ensemble(
    vehicle: VehicleParams,
    controller,
    scenario: Scenario,
    keys,
    *,
    batched: Sequence[str] = ("scenario", "key"),
    integrator: str = "rk4",
    record: bool = False,
    decimation: int = 1,
):
    """Fly N members in one compiled call.

    ``batched`` names the arguments that carry a leading member axis (any of vehicle, controller,
    scenario, key); the others are shared. ``keys`` is an (N, 2) array of PRNG keys (or a single
    key when "key" is not batched). Returns stacked Metrics (record=False) or a stacked Trajectory
    (record=True keeps every step before decimating: memory grows as N × steps × ~45 floats, so
    large ensembles should stream metrics only).
    Changing only values (not shapes, static options or N) reuses the compiled function.
    """
    unknown = set(batched) - set(BATCHABLE)
    if unknown:
        raise ValueError(
            f"batched: unknown argument(s) {sorted(unknown)}; allowed: {', '.join(BATCHABLE)}"
        )
    if not batched:
        raise ValueError("batched: name at least one of " + ", ".join(BATCHABLE))
    get_integrator(integrator)
    return _ensemble_jit(
        vehicle, controller, scenario, keys, integrator, decimation, record, tuple(sorted(batched))
    )


def member(tree, i: int):
    """Member ``i`` of a stacked pytree."""
    return jax.tree.map(lambda x: x[i], tree)


@functools.partial(jax.jit, static_argnames=("integrator",))
def _open_loop_jit(vehicle, commands, dt, state0, wind, key, integrator):
    integrate = get_integrator(integrator)
    hubs = hub_positions(vehicle)
    frame = wind_frame(wind)
    dtype = commands.dtype
    key_init, key_noise = jax.random.split(key)
    n_rotors = vehicle.n_rotors

    def step(carry, inputs):
        state, dryden, k = carry
        cmd, noise = inputs
        t = k.astype(dtype) * dt
        w, dryden = turbulent_wind(wind, frame, dryden, noise, t, state, dt)
        commanded = tuple(cmd[i] for i in range(n_rotors))
        target = motor_target(
            healthy(n_rotors), commanded, vehicle.rotor_speed_min, vehicle.rotor_speed_max
        )

        def deriv(b):
            return body_derivative(b, vehicle, target, w, hubs)

        new_state = renormalize(integrate(deriv, state, dt))
        row = sample(
            t, state, cmd, w, jnp.zeros(4, dtype), jnp.ones(n_rotors, dtype), jnp.zeros((), bool)
        )
        return (new_state, dryden, k + 1), row

    n = commands.shape[0]
    blocks = jax.vmap(lambda i: jnp.stack(block_noise(key_noise, i, dtype)))(
        jnp.arange(-(-n // NOISE_BLOCK), dtype=jnp.int32)
    )  # (blocks, channels, NOISE_BLOCK): the closed loop's noise for the same key
    rows = jnp.moveaxis(blocks, 1, 0).reshape(N_NOISE, -1)[:, :n]
    noise = tuple(rows[i] for i in range(N_NOISE))
    dryden0 = stationary_dryden_state(jax.random.normal(key_init, (N_NOISE,), dtype))
    (final, _, _), samples = jax.lax.scan(
        step, (to_body(state0), dryden0, jnp.zeros((), jnp.int32)), (commands, noise)
    )
    return Trajectory(**samples, final_state=to_state(final))


def simulate_open_loop(
    vehicle: VehicleParams,
    rotor_speed_cmd,
    dt: float,
    initial_state: State | None = None,
    wind: Wind | None = None,
    key=None,
    *,
    integrator: str = "rk4",
) -> Trajectory:
    """Replay an (n, rotors) array of rotor speed commands [rad/s] through motors and dynamics
    (no controller, no faults). Commands pass the motors' one speed rule (``faults.motor_target``:
    clipped to [rotor_speed_min, rotor_speed_max]). Samples are the states before each command;
    ``final_state`` the state after the last one. ``wind`` defaults to calm; ``key`` drives its
    turbulence."""
    commands = jnp.asarray(rotor_speed_cmd, dtype=jnp.result_type(float))
    if commands.ndim != 2 or commands.shape[1] != vehicle.n_rotors:
        raise ValueError(
            f"rotor_speed_cmd: expected shape (n, {vehicle.n_rotors}), got {commands.shape}"
        )
    if not dt > 0:
        raise ValueError(f"dt: must be > 0, got {dt}")
    state0 = initial_state if initial_state is not None else hover_state(vehicle)
    wind = wind if wind is not None else Wind.calm()
    return _open_loop_jit(
        vehicle,
        commands,
        dt,
        state0,
        wind,
        _default_key(key, wind),
        integrator,
    )
