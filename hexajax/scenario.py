"""Flight scenarios: command schedule, faults, wind, initial state, vehicle perturbation."""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

from hexajax.control.loop import Command
from hexajax.dynamics import State, initial_state
from hexajax.faults import Faults
from hexajax.pytree import Leaf, pytree_dataclass, static_field
from hexajax.sensors import Sensors
from hexajax.vehicle import VehicleParams
from hexajax.wind import Wind

MANOEUVRE_STEP_DEG = 5.0  # the tilt steps of CommandSchedule.step_manoeuvre
ROLL_STEP_S = 1.0  # its +5° roll step (the +5° pitch step comes at 0.5 s)
PITCH_REVERSAL = 0.55  # the share of the flight at which its pitch command turns to -5°
# A fault onset before which the overshoot of the steps is read whole: the roll step has had
# this long to peak (a loop of 5 rad/s or more peaks within it), and the -10° pitch reversal,
# which is no +5° step, has not come.
STEP_PEAK_S = 0.5


def overshoot_readable(onset_s, duration):
    """Whether a flight of the steps manoeuvre whose first fault starts at ``onset_s`` shows the
    fault-free overshoot of both steps before it (elementwise)."""
    onset_s = np.asarray(onset_s, dtype=float)
    return (onset_s >= ROLL_STEP_S + STEP_PEAK_S) & (onset_s <= PITCH_REVERSAL * duration)


@pytree_dataclass
class CommandSchedule:
    """Piecewise-constant commands: from ``times[j]`` on, ``values[j]`` = [altitude [m],
    roll [rad], pitch [rad], yaw [rad]] hold, optionally followed by a horizontal position set
    point [x, y] [m] (6 columns; read by position hold only, default the origin). ``times[0]``
    should be 0."""

    times: Leaf  # (K,) [s], ascending
    values: Leaf  # (K, 4) or (K, 6)

    @classmethod
    def hold(cls, altitude=0.0, roll=0.0, pitch=0.0, yaw=0.0) -> CommandSchedule:
        return cls(np.zeros(1), np.array([[altitude, roll, pitch, yaw]], dtype=float))

    @classmethod
    def step_manoeuvre(
        cls, duration: float, altitude: float = 10.0, step_deg: float = MANOEUVRE_STEP_DEG
    ):
        """Hold ``altitude``; +5° pitch at 0.5 s, +5° roll at 1 s; pitch to −5° at 55 % and roll
        back to 0 at 75 % of the flight (so that tracking after mid-flight faults counts too).
        The manoeuvre of tuning ensembles and robustness sweeps."""
        s = math.radians(step_deg)
        times = [0.0, 0.5, ROLL_STEP_S, PITCH_REVERSAL * duration, 0.75 * duration]
        values = [
            [altitude, 0.0, 0.0, 0.0],
            [altitude, 0.0, s, 0.0],
            [altitude, s, s, 0.0],
            [altitude, s, -s, 0.0],
            [altitude, 0.0, -s, 0.0],
        ]
        return cls(np.array(times), np.array(values))

    @classmethod
    def waypoints(cls, times, points, altitude: float = 10.0, yaw: float = 0.0):
        """Hold ``altitude`` and fly to ``points[j]`` = (x, y) [m] from ``times[j]`` on (with
        position hold; roll and pitch commands are the position loop's)."""
        points = np.asarray(points, dtype=float)
        times = np.asarray(times, dtype=float).reshape(-1)
        if points.ndim != 2 or points.shape[-1] != 2 or len(points) == 0:
            raise ValueError(
                f"waypoints: points must be a non-empty (k, 2) array of (x, y) [m], "
                f"got shape {points.shape}"
            )
        if len(times) != len(points):
            raise ValueError(
                f"waypoints: {len(times)} times for {len(points)} points; give one time per point"
            )
        if times[0] != 0.0 or np.any(np.diff(times) <= 0) or not np.all(np.isfinite(times)):
            raise ValueError(
                f"waypoints: times must start at 0 and increase strictly, got {times.tolist()}"
            )
        k = len(points)
        values = np.column_stack(
            [np.full(k, altitude), np.zeros(k), np.zeros(k), np.full(k, yaw), points]
        )
        return cls(times, values)

    def at(self, t) -> Command:
        idx = jnp.clip(jnp.sum(t >= jnp.asarray(self.times)) - 1, 0, None)
        v = jnp.asarray(self.values)[idx]
        x, y = (v[4], v[5]) if v.shape[-1] >= 6 else (jnp.zeros_like(v[0]),) * 2
        return Command(altitude=v[0], roll=v[1], pitch=v[2], yaw=v[3], x=x, y=y)


@pytree_dataclass
class Scenario:
    """One flight. ``duration`` and ``dt`` are static (they fix the number of steps); everything
    else is traced and may carry a leading ensemble axis."""

    commands: CommandSchedule
    faults: Faults
    wind: Wind
    initial: State
    window_edges: Leaf  # (W+1,) [s] metric windows [e_j, e_{j+1})
    mass_scale: float = 1.0  # flown vehicle mass / model mass
    inertia_scale: Leaf = dataclasses.field(default_factory=lambda: np.ones(3))
    # flown / model rotor thrust and torque coefficients (air density, propellers) and motor
    # time constant: an identified vehicle's uncertainty (hexajax identify's envelope)
    thrust_scale: float = 1.0
    motor_lag_scale: float = 1.0
    recovery_band_deg: float = 1.0  # recovered: roll and pitch error within this band...
    recovery_hold_s: float = 1.0  # ...for this long
    sensors: Sensors | None = None  # None: the controllers read the true state
    duration: float = static_field(default=10.0)  # [s]
    dt: float = static_field(default=0.01)  # [s], also the TDC delay L

    def __post_init__(self):
        # The static fields only (leaves may be tracers): the invariants the rollout relies on.
        if not (self.dt > 0 and self.duration > 0):
            raise ValueError(
                f"Scenario: duration and dt must be > 0, got {self.duration}, {self.dt}"
            )
        if abs(self.duration / self.dt - round(self.duration / self.dt)) > 1e-6:
            raise ValueError(
                f"Scenario: duration {self.duration} s is not a whole number of "
                f"steps of dt = {self.dt} s"
            )

    @property
    def n_steps(self) -> int:
        return int(round(self.duration / self.dt))

    @classmethod
    def hover(
        cls,
        vehicle: VehicleParams,
        duration: float = 10.0,
        dt: float = 0.01,
        altitude: float = 10.0,
        faults: Faults | None = None,
        wind: Wind | None = None,
        sensors: Sensors | None = None,
    ) -> Scenario:
        """Hold attitude level at ``altitude``, starting there in hover. ``sensors``: what the
        controllers read (None: the true state; ``Sensors.preset("typical")``, ...)."""
        faults = faults if faults is not None else Faults.none()
        return cls(
            commands=CommandSchedule.hold(altitude=altitude),
            faults=faults,
            wind=wind if wind is not None else Wind.calm(),
            initial=initial_state(vehicle, position=(0.0, 0.0, altitude)),
            window_edges=default_windows(faults, duration),
            sensors=sensors,
            duration=duration,
            dt=dt,
        )

    @classmethod
    def paper(
        cls,
        vehicle: VehicleParams | None = None,
        duration: float = 50.0,
        dt: float = 0.01,
        wind: bool = True,
        sensors: Sensors | None = None,
    ) -> Scenario:
        """§4: climb from the ground to 10 m and hold; +5° pitch at 3 s; +5° roll added at 5 s;
        motor 3 F1 at 10 s, motor 1 F1 at 20 s, motor 4 F2 (α = 0.5, incipient) at 30 s; yaw
        commanded to 0 (the allocator gives it up once unreachable). Windows: nominal 6–10 s,
        then between fault onsets."""
        vehicle = vehicle or VehicleParams.default()
        five = math.radians(5.0)
        commands = CommandSchedule(
            times=np.array([0.0, 3.0, 5.0]),
            values=np.array(
                [[10.0, 0.0, 0.0, 0.0], [10.0, 0.0, five, 0.0], [10.0, five, five, 0.0]]
            ),
        )
        edges = np.array([6.0, 10.0, 20.0, 30.0, 50.0])
        edges = np.minimum(edges, duration)
        return cls(
            commands=commands,
            faults=Faults.paper(),
            wind=Wind.paper() if wind else Wind.calm(),
            initial=initial_state(vehicle),
            window_edges=edges,
            sensors=sensors,
            duration=duration,
            dt=dt,
        )


def default_windows(faults: Faults, duration: float, start: float = 0.0) -> np.ndarray:
    """The one rule for metric windows: [start, fault onsets after it within the flight
    (sorted), duration] — a nominal window, then one window after each fault. ``start`` skips
    a take-off (the paper's flight: 6 s); it falls back to 0 if the flight is not longer."""
    start = start if start < duration else 0.0
    onsets = np.sort(np.asarray(faults.onset, dtype=float).ravel())
    onsets = np.unique(onsets[(onsets > start) & (onsets < duration)])
    return np.concatenate([[start], onsets, [duration]])


def flown_vehicle(vehicle: VehicleParams, scenario: Scenario) -> VehicleParams:
    """The vehicle actually flown: the model vehicle with the scenario's mass, inertia, rotor
    thrust and motor time-constant scales (each exact at 1)."""
    thrust, lag = scenario.thrust_scale, scenario.motor_lag_scale
    return dataclasses.replace(
        vehicle,
        mass=vehicle.mass * scenario.mass_scale,
        inertia=jnp.asarray(vehicle.inertia) * jnp.asarray(scenario.inertia_scale),
        thrust_coeff=vehicle.thrust_coeff * thrust,
        thrust_coeff_linear=vehicle.thrust_coeff_linear * thrust,
        moment_coeff=vehicle.moment_coeff * thrust,
        moment_coeff_linear=vehicle.moment_coeff_linear * thrust,
        motor_bandwidth=vehicle.motor_bandwidth / lag,
        motor_quadratic_up=vehicle.motor_quadratic_up / lag,
        motor_quadratic_down=vehicle.motor_quadratic_down / lag,
    )
