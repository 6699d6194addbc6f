"""The closed-loop step of one flight, as a public ``init`` / ``step`` pair (the brax and
crazyflow shape), so that users can write their own loops; ``hexajax.rollout`` scans it.

    loop = ClosedLoop(vehicle, controller, scenario)        # precomputes what every step needs
    init_key, noise_key = jax.random.split(key)
    state = loop.init(init_key)
    for k in range(scenario.n_steps):
        state, sample = loop.step(state, loop.noise(noise_key, k))
    metrics = loop.finish(state)

A step: crash test on the carried state → measurement → controller → wind → faults → motors and
rigid body (one integrator step) → metrics. Nothing inside it branches on configuration; a
crashed flight is frozen (every later step returns its state unchanged).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from hexajax import vec
from hexajax.allocation import Allocator
from hexajax.control.loop import control_step, init_memory
from hexajax.control.measurement import measure
from hexajax.dynamics import Body, body_derivative, hub_positions, renormalize, to_body, to_state
from hexajax.faults import motor_target, rotor_health
from hexajax.fusion import share
from hexajax.integrators import get_integrator
from hexajax.metrics import (
    AIRBORNE_ALTITUDE,
    Metrics,
    accumulate,
    crash_reason,
    finalize,
    init_accumulator,
)
from hexajax.pytree import pytree_dataclass
from hexajax.rotation import quat_to_euler
from hexajax.scenario import Scenario, flown_vehicle
from hexajax.vehicle import VehicleParams
from hexajax.wind import (
    N_NOISE,
    Wind,
    WindFrame,
    dryden_step,
    mean_wind,
    stationary_dryden_state,
    turbulence_to_inertial,
    wind_frame,
)

NOISE_BLOCK = 100  # steps per block of turbulence noise


@pytree_dataclass
class LoopState:
    """What one flight carries from step to step."""

    body: Body  # rigid body and rotors (structure of arrays)
    memory: object  # controller memory (hexajax.control.loop.ControllerMemory)
    dryden: jnp.ndarray  # turbulence filter states
    acc: object  # streamed metric accumulators (hexajax.metrics)
    crashed: jnp.ndarray
    crash_time: jnp.ndarray
    reason: jnp.ndarray  # CRASH_REASONS index, set at the crash
    non_finite: jnp.ndarray  # the last step produced a non-finite state (kept out of the carry)
    airborne: jnp.ndarray
    step: jnp.ndarray


def _freeze(stop, old, new):
    return jax.tree.map(lambda a, b: jnp.where(stop, a, b), old, new)


def sample(t, body: Body, rotor_cmd, wind, command, health, crashed) -> dict:
    """One row of a recorded Trajectory (the state before the step)."""
    state = to_state(body)
    return dict(
        t=t,
        position=state.position,
        velocity=state.velocity,
        quaternion=state.quaternion,
        euler=quat_to_euler(state.quaternion),
        body_rates=state.body_rates,
        rotor_speed=state.rotor_speed,
        rotor_command=jnp.stack(rotor_cmd),
        wind=jnp.stack(wind),
        command=command,
        health=jnp.stack(health),
        crashed=crashed,
    )


def turbulent_wind(wind: Wind, frame: WindFrame, dryden, noise, t, body: Body, dt):
    """Total inertial wind (3-tuple) over the step, and the new turbulence filter state."""
    w_mean = mean_wind(wind, t, body.position[2], frame)
    rel = vec.sub(body.velocity, w_mean)
    airspeed = jnp.sqrt(vec.dot(rel, rel) + 1e-18)
    dryden, turb = dryden_step(dryden, noise, wind, body.position[2], airspeed, dt)
    return vec.add(w_mean, turbulence_to_inertial(wind, turb, frame)), dryden


def block_noise(key, index, dtype):
    """Turbulence noise of block ``index``: one row of NOISE_BLOCK normals per channel, so that
    step k always gets column k % NOISE_BLOCK of block k // NOISE_BLOCK (same key, same wind,
    whatever the duration or decimation)."""
    rows = jax.random.normal(jax.random.fold_in(key, index), (N_NOISE, NOISE_BLOCK), dtype)
    return tuple(rows[i] for i in range(N_NOISE))


class ClosedLoop:
    """The step of one flight of ``controller`` on ``vehicle`` (what the controller knows; the
    scenario's mass/inertia scales give the vehicle flown). Build it inside the trace (jit,
    vmap, grad) that runs the loop: it holds traced values and is not itself a pytree.

    ``record``: ``step`` also returns a Trajectory row; ``smoothing`` > 0: smooth rotor limits
    in the allocator (for optimisation only: it changes the model)."""

    def __init__(
        self,
        vehicle: VehicleParams,
        controller,
        scenario: Scenario,
        *,
        integrator: str = "rk4",
        record: bool = False,
        smoothing: float = 0.0,
    ):
        self.vehicle, self.controller, self.scenario = vehicle, controller, scenario
        self.record = record
        self.dt = scenario.dt
        self.dtype = jnp.asarray(scenario.initial.position).dtype
        self.flown = flown_vehicle(vehicle, scenario)
        self.alloc = Allocator.for_vehicle(vehicle, smoothing)
        self.frame = wind_frame(scenario.wind)
        self.coeffs = controller.prepare(vehicle, scenario.dt)
        self.hubs = hub_positions(self.flown)
        self.integrate = get_integrator(integrator)

    def init(self, key) -> LoopState:
        """The state at t = 0 (``key`` draws the stationary turbulence filter state)."""
        sc, dtype = self.scenario, self.dtype
        body = to_body(sc.initial)
        command0 = sc.commands.at(jnp.zeros((), dtype))
        return LoopState(
            body=body,
            memory=init_memory(self.controller, measure(body), command0),
            dryden=stationary_dryden_state(jax.random.normal(key, (N_NOISE,), dtype)),
            acc=init_accumulator(sc.window_edges, sc.duration, dtype),
            crashed=jnp.zeros((), bool),
            crash_time=jnp.full((), jnp.inf, dtype),
            reason=jnp.zeros((), jnp.int32),
            non_finite=jnp.zeros((), bool),
            airborne=body.position[2] > AIRBORNE_ALTITUDE,
            step=jnp.zeros((), jnp.int32),
        )

    def noise(self, key, k):
        """The turbulence noise of step ``k`` (N_NOISE scalars) for the noise key ``key``."""
        block = block_noise(key, k // NOISE_BLOCK, self.dtype)
        return tuple(row[k % NOISE_BLOCK] for row in block)

    def step(self, c: LoopState, noise):
        """(next state, Trajectory row or None): one control period of the flight."""
        sc, dt, model, flown = self.scenario, self.dt, self.vehicle, self.flown
        n_rotors = model.n_rotors
        t = c.step.astype(self.dtype) * dt
        # Crash test on the carried state only: a test on the new state would be fused by XLA
        # into every component's update and recompute the whole step per component.
        reason = crash_reason(c.body, c.airborne, c.non_finite)
        crashed = c.crashed | (reason > 0)
        crash_time = jnp.where(crashed & ~c.crashed, t, c.crash_time)
        reason = jnp.where(crashed & ~c.crashed, reason, c.reason)

        meas = measure(c.body)
        cmd = sc.commands.at(t)
        memory, rotor_cmd, saturated, demand_finite = control_step(
            self.controller, self.coeffs, c.memory, meas, cmd, model, self.alloc, dt
        )
        wind, dryden = turbulent_wind(sc.wind, self.frame, c.dryden, noise, t, c.body, dt)
        health = rotor_health(sc.faults, t, n_rotors)
        saturated, wind, health = share((saturated, wind, health))  # used by several outputs
        target = motor_target(health, rotor_cmd, flown.rotor_speed_max)

        def deriv(b):
            return body_derivative(b, flown, target, wind, self.hubs)

        # Stored once (share): the finiteness test below must not recompute the whole step.
        new_body = share(renormalize(self.integrate(deriv, c.body, dt)))
        # A non-finite value never enters the carry (it would poison gradients); the flight is
        # over instead, with its own crash reason at the next step's test.
        non_finite = ~demand_finite
        for leaf in jax.tree.leaves(new_body):
            non_finite = non_finite | ~jnp.isfinite(leaf)
        new_body, memory = jax.tree.map(
            lambda new, old: jnp.where(jnp.isfinite(new), new, old), (new_body, memory),
            (c.body, c.memory),
        )  # fmt: skip
        effort = sum(u * u for u in rotor_cmd) / (n_rotors * model.rotor_speed_max**2)
        acc = accumulate(
            c.acc, t, dt, meas, cmd, effort, saturated, sc.recovery_band_deg, sc.recovery_hold_s,
        )  # fmt: skip
        airborne = c.airborne | (c.body.position[2] > AIRBORNE_ALTITUDE)
        advanced = LoopState(new_body, memory, dryden, acc, crashed, crash_time, reason,
                             non_finite, airborne, c.step + 1)  # fmt: skip
        frozen = LoopState(c.body, c.memory, c.dryden, c.acc, crashed, crash_time, reason,
                           c.non_finite, c.airborne, c.step + 1)  # fmt: skip
        new = _freeze(crashed, frozen, advanced)
        if not self.record:
            return new, None
        command = jnp.stack([cmd.altitude, cmd.roll, cmd.pitch, cmd.yaw])
        return new, sample(t, c.body, rotor_cmd, wind, command, health[0], crashed)

    def finish(self, c: LoopState) -> Metrics:
        """The flight's metrics (the last state gets its crash test too)."""
        last = crash_reason(c.body, c.airborne, c.non_finite)
        ended = c.crashed | (last > 0)
        crash_time = jnp.where(ended & ~c.crashed, self.scenario.duration, c.crash_time)
        reason = jnp.where(ended & ~c.crashed, last, c.reason)
        return finalize(c.acc, self.dt, ended, crash_time, c.body.body_rates[2], reason)
