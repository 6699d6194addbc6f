"""The closed-loop step of one flight, as a public ``init`` / ``step`` pair (the brax and
crazyflow shape), so that users can write their own loops; ``hexajax.rollout`` scans it.

    loop = ClosedLoop(vehicle, controller, scenario)        # precomputes what every step needs
    init_key, noise_key = jax.random.split(key)
    state = loop.init(init_key)
    for k in range(scenario.n_steps):
        state, sample = loop.step(state, loop.noise(noise_key, k))
    metrics = loop.finish(state)

A step: crash test on the carried state → measurement (the truth, or sensors and the onboard
estimate with their latency: ``hexajax.sensors``, when ``scenario.sensors`` is set) → controller
→ actuator latency → wind → faults → motors and rigid body (one integrator step) → metrics.
Nothing inside it branches on configuration; a crashed flight is frozen (every later step
returns its state unchanged).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from hexajax import sensors as sensing
from hexajax import vec
from hexajax.allocation import Allocator
from hexajax.control.loop import ControllerMemory, control_step, features_of, init_memory, prepare
from hexajax.control.measurement import measure
from hexajax.dynamics import Body, body_derivative, hub_positions, renormalize, to_body, to_state
from hexajax.faults import fault_gain, motor_target, rotor_health
from hexajax.fusion import share
from hexajax.integrators import get_integrator
from hexajax.metrics import (
    AIRBORNE_ALTITUDE,
    IsolationLog,
    Metrics,
    accumulate,
    crash_reason,
    finalize,
    init_accumulator,
    init_isolation_log,
    log_isolations,
)
from hexajax.pytree import Leaf, pytree_dataclass
from hexajax.rotation import quat_to_euler
from hexajax.scenario import Scenario, flown_vehicle
from hexajax.sensors import SensorState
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

NOISE_BLOCK = 100  # steps per block of turbulence and sensor noise
SENSOR_STREAM = 0x5E45  # sensor noise key: fold_in(noise key, SENSOR_STREAM)
WALK_STREAM = 0x3A1C  # sensor random walks, per block: fold_in(sensor key, WALK_STREAM)


@pytree_dataclass
class LoopState:
    """What one flight carries from step to step."""

    body: Body  # rigid body and rotors (structure of arrays)
    memory: ControllerMemory
    dryden: Leaf  # turbulence filter states
    acc: tuple  # streamed metric accumulators (hexajax.metrics)
    crashed: Leaf
    crash_time: Leaf
    reason: Leaf  # CRASH_REASONS index, set at the crash
    non_finite: Leaf  # the last step produced a non-finite state (kept out of the carry)
    airborne: Leaf
    step: Leaf
    last_command: tuple  # the controller's rotor commands of the previous step [rad/s]
    sensing: SensorState | None = None  # None: the controllers read the truth
    isolations: IsolationLog | None = None  # controllers with FDI only


def _freeze(stop, old, new):
    return jax.tree.map(lambda a, b: jnp.where(stop, a, b), old, new)


def sample(t, body: Body, rotor_cmd, wind, command, health, crashed, euler_read=None) -> dict:
    """One row of a recorded Trajectory (the state before the step)."""
    state = to_state(body)
    euler = quat_to_euler(state.quaternion)
    return dict(
        t=t,
        position=state.position,
        velocity=state.velocity,
        quaternion=state.quaternion,
        euler=euler,
        euler_read=euler if euler_read is None else jnp.stack(euler_read),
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


def block_noise(key, index, dtype, channels=N_NOISE):
    """Noise of block ``index``: one row of NOISE_BLOCK normals per channel, so that step k
    always gets column k % NOISE_BLOCK of block k // NOISE_BLOCK (same key, same wind and
    sensor noise, whatever the duration or decimation)."""
    rows = jax.random.normal(jax.random.fold_in(key, index), (channels, NOISE_BLOCK), dtype)
    return tuple(rows[i] for i in range(channels))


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
        self.coeffs = prepare(controller, vehicle, scenario.dt)
        self.fdi = features_of(controller).fdi
        if self.fdi:  # per rotor, the earliest fault onset [s] (inf: none): once per rollout
            f = scenario.faults
            self.onsets = tuple(
                jnp.min(jnp.where(f.motor == i, f.onset, jnp.inf)) for i in range(vehicle.n_rotors)
            )
        self.hubs = hub_positions(self.flown)
        self.integrate = get_integrator(integrator)
        self.sensors = scenario.sensors
        if self.sensors is not None:
            self.sensor_coeffs = sensing.prepare(self.sensors, scenario.dt)
            self.hover_speed = self.flown.hover_rotor_speed()

    def init(self, key) -> LoopState:
        """The state at t = 0 (``key`` draws the stationary turbulence filter state)."""
        sc, dtype = self.scenario, self.dtype
        body = to_body(sc.initial)
        command0 = sc.commands.at(jnp.zeros((), dtype))
        truth = measure(body)
        sensor_state = None
        if self.sensors is not None:  # the body starts trimmed for its estimate
            sensor_state, body = sensing.init_state(
                self.sensors,
                self.sensor_coeffs,
                body,
                jax.random.fold_in(key, 1),
                self.vehicle.gravity,
            )
            truth = measure(body)
        return LoopState(
            body=body,
            memory=init_memory(self.controller, truth, command0, body.rotor_speed, self.alloc),
            dryden=stationary_dryden_state(jax.random.normal(key, (N_NOISE,), dtype)),
            acc=init_accumulator(sc.window_edges, sc.duration, dtype),
            crashed=jnp.zeros((), bool),
            crash_time=jnp.full((), jnp.inf, dtype),
            reason=jnp.zeros((), jnp.int32),
            non_finite=jnp.zeros((), bool),
            airborne=body.position[2] > AIRBORNE_ALTITUDE,
            step=jnp.zeros((), jnp.int32),
            last_command=tuple(body.rotor_speed),
            sensing=sensor_state,
            isolations=init_isolation_log(dtype) if self.fdi else None,
        )

    def block(self, key, index, length=NOISE_BLOCK):
        """The noise of steps [index·NOISE_BLOCK, … + length) for the noise key ``key``: a pair
        (turbulence rows (N_NOISE,), sensor rows (N_SENSOR_NOISE + N_WALK_NOISE,) or None), each
        row (length,)."""
        wind = tuple(row[:length] for row in block_noise(key, index, self.dtype))
        if self.sensors is None:
            return wind, None
        key = jax.random.fold_in(key, SENSOR_STREAM)
        rows = block_noise(key, index, self.dtype, sensing.N_SENSOR_NOISE)
        # Random-walk increments once per block (at its last step), scaled to the block.
        walk_key = jax.random.fold_in(jax.random.fold_in(key, WALK_STREAM), index)
        walk = jax.random.normal(walk_key, (sensing.N_WALK_NOISE,), self.dtype)
        last = jnp.arange(length) == NOISE_BLOCK - 1
        walks = tuple(jnp.where(last, w * NOISE_BLOCK**0.5, 0.0) for w in walk)
        return wind, tuple(row[:length] for row in rows) + walks

    def noise(self, key, k):
        """The noise of step ``k`` for the noise key ``key`` (what ``step`` takes)."""
        return jax.tree.map(lambda row: row[k % NOISE_BLOCK], self.block(key, k // NOISE_BLOCK))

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

        wind_noise, sensor_noise = noise
        truth = measure(c.body)
        meas, sensor_state, estimate_errors = truth, c.sensing, (0.0, 0.0)
        alignment = (0.0, 0.0)
        if self.sensors is not None:  # then the carry holds the sensors' state
            assert c.sensing is not None
            alignment = c.sensing.alignment
            sensor_state, meas, estimate_errors = sensing.sense(
                self.sensors,
                self.sensor_coeffs,
                c.sensing,
                c.body,
                truth,
                sensor_noise,
                dt,
                model.gravity,
                self.hover_speed,
            )
        horizontal = (
            c.body.position[0],
            c.body.position[1],
            c.body.velocity[0],
            c.body.velocity[1],
        )  # the truth: GNSS is not modelled
        memory, rotor_cmd, saturated, demand_finite, cmd = control_step(
            self.controller,
            self.coeffs,
            c.memory,
            meas,
            sc.commands.at(t),
            model,
            self.alloc,
            dt,
            horizontal,
        )
        applied = rotor_cmd
        if self.sensors is not None:
            assert sensor_state is not None
            sensor_state, applied = sensing.actuate(self.sensors, sensor_state, rotor_cmd)
        wind, dryden = turbulent_wind(sc.wind, self.frame, c.dryden, wind_noise, t, c.body, dt)
        health = rotor_health(sc.faults, t, n_rotors)
        saturated, wind, health = share((saturated, wind, health))  # used by several outputs
        isolations = c.isolations
        if self.fdi:  # then the carry holds the FDI's memory and its isolation log
            assert isolations is not None and c.memory.fdi is not None and memory.fdi is not None
            faulty = tuple((g < 0.999) | (o < 0.0) | (s < 0.0) for g, o, s in zip(*health))
            isolations = log_isolations(
                isolations, t, c.memory.fdi.isolated, memory.fdi.isolated, faulty, self.onsets
            )
        target = motor_target(health, applied, flown.rotor_speed_min, flown.rotor_speed_max)

        def deriv(b):
            return body_derivative(b, flown, target, wind, self.hubs)

        # Stored once (share): the finiteness test below must not recompute the whole step.
        new_body = share(renormalize(self.integrate(deriv, c.body, dt)))
        # A non-finite value never enters the carry (it would poison gradients); the flight is
        # over instead, with its own crash reason at the next step's test.
        non_finite = ~demand_finite
        for leaf in jax.tree.leaves(new_body):
            non_finite = non_finite | ~jnp.isfinite(leaf)
        new_body, memory, sensor_state = jax.tree.map(
            lambda new, old: jnp.where(jnp.isfinite(new), new, old),
            (new_body, memory, sensor_state),
            (c.body, c.memory, c.sensing),
        )
        if self.sensors is not None:
            sensor_state = sensing.observe_motion(
                self.sensors, sensor_state, c.body, new_body, dt, flown.gravity
            )
        scale = 1.0 / (n_rotors * model.rotor_speed_max**2)
        effort = sum(u * u for u in rotor_cmd) * scale
        activity = sum((u - v) ** 2 for u, v in zip(rotor_cmd, c.last_command)) * scale
        drift = jnp.sqrt((horizontal[0] - cmd.x) ** 2 + (horizontal[1] - cmd.y) ** 2)
        acc = accumulate(
            c.acc,
            t,
            dt,
            truth,
            cmd,
            effort,
            saturated,
            sc.recovery_band_deg,
            sc.recovery_hold_s,
            activity,
            estimate_errors,
            drift,
            alignment,
        )
        airborne = c.airborne | (c.body.position[2] > AIRBORNE_ALTITUDE)
        advanced = LoopState(
            body=new_body,
            memory=memory,
            dryden=dryden,
            acc=acc,
            crashed=crashed,
            crash_time=crash_time,
            reason=reason,
            non_finite=non_finite,
            airborne=airborne,
            step=c.step + 1,
            last_command=tuple(rotor_cmd),
            sensing=sensor_state,
            isolations=isolations,
        )
        # A crashed member keeps its state, frozen; only the crash record and the clock move.
        frozen = dataclasses.replace(
            c, crashed=crashed, crash_time=crash_time, reason=reason, step=c.step + 1
        )
        new = _freeze(crashed, frozen, advanced)
        if not self.record:
            return new, None
        command = jnp.stack([cmd.altitude, cmd.roll, cmd.pitch, cmd.yaw])  # as followed
        return new, sample(t, c.body, rotor_cmd, wind, command, health[0], crashed, meas.euler)

    def finish(self, c: LoopState) -> Metrics:
        """The flight's metrics (the last state gets its crash test too)."""
        last = crash_reason(c.body, c.airborne, c.non_finite)
        ended = c.crashed | (last > 0)
        crash_time = jnp.where(ended & ~c.crashed, self.scenario.duration, c.crash_time)
        reason = jnp.where(ended & ~c.crashed, last, c.reason)
        return finalize(
            c.acc,
            self.dt,
            ended,
            crash_time,
            c.body.body_rates[2],
            reason,
            c.isolations,
            self.missed(c),
        )

    def missed(self, c: LoopState):
        """Dead or reversed rotors (fault onset ≥ 1 s before the end) the FDI did not isolate
        (every such rotor, for a controller without FDI)."""
        f, end = self.scenario.faults, self.scenario.duration
        final = fault_gain(jnp.inf, f.onset, f.alpha, f.rate) + f.offset
        severe = (f.onset <= end - 1.0) & ((final <= 0.25) | (f.reversed > 0.5))
        rotors = c.isolations.rotors if self.fdi and c.isolations is not None else 0
        missed = jnp.zeros((), jnp.int32)
        for i in range(self.vehicle.n_rotors):
            hit = jnp.any(severe & (f.motor == i))
            missed = missed + jnp.where(hit & (((rotors >> i) & 1) == 0), 1, 0)
        return missed
