"""The one ensemble layer of tuning and sweeps: axes → member rows → stacked scenarios + keys.

Every member flies from hover at ``Flight.altitude`` (holding level attitude, or the tuning
manoeuvre's attitude steps) with its fault set starting at its onset, its wind (shear, a 1−cos
gust ``gust_delay`` after the onset, Dryden turbulence) and its mass/inertia scales. Metric
windows are [0, onset, duration]: interval PRE_FAULT before the faults, POST_FAULT after.

Turbulence keys have one formula, ``fold_in(PRNGKey(seed), stream + realisation)``; the caller
says what a realisation is. Sweeps use the seed index, so members that differ only in their
fault, wind level, vehicle or controller fly the same air (common random numbers); tuning gives
every member its own realisation (diverse air to train on) and each split its own ``stream``.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import numpy as np
import pandas as pd

from hexajax.dynamics import initial_state
from hexajax.errors import ConfigError
from hexajax.fault_sets import FaultSet
from hexajax.faults import Faults
from hexajax.modes import Manoeuvre
from hexajax.scenario import CommandSchedule, Scenario
from hexajax.sensors import stack_presets
from hexajax.vehicle import VehicleParams
from hexajax.wind import Wind

PRE_FAULT, POST_FAULT = 1, 2  # metric intervals (0 is the whole flight)
# The axes of a member row, in product order (outermost first), and their column names.
AXES = (
    "faults",
    "onset_s",
    "turbulence_w20",
    "gust_m_s",
    "shear_w20",
    "seed",
    "mass_scale",
    "inertia_scale",
    "thrust_scale",
    "motor_lag_scale",
    "sensors",
)
PERMUTATION_MAX = 10_000_000  # products up to this are sampled by numpy's choice


@dataclasses.dataclass(frozen=True)
class Flight:
    """What every member of an ensemble shares."""

    duration: float = 6.0  # [s]
    dt: float = 0.01  # [s]
    fault_spacing: float = 1.0  # [s] between the faults of a multi-fault set
    manoeuvre: Manoeuvre = "steps"  # steps: CommandSchedule.step_manoeuvre's ±5° steps
    altitude: float = 10.0  # [m] start and commanded altitude
    gust_delay: float = 0.5  # [s] gust onset after the first fault
    gust_duration: float = 1.0  # [s]
    gust_lateral: tuple[float, float] = (0.0, 0.0)  # [m/s] gust y, z (the gust_m_s axis is x)
    # Fly the sensor model (each member its ``sensors`` preset, hexajax.sensors) — in one
    # compiled function for every preset; False: every member reads the true state.
    sensing: bool = False


@dataclasses.dataclass(frozen=True)
class Ensemble:
    """A stacked scenario batch, its (N, 2) keys and one row per member (the axis values)."""

    scenario: Scenario
    keys: np.ndarray
    rows: pd.DataFrame

    @property
    def size(self) -> int:
        return len(self.rows)

    @property
    def labels(self) -> list[dict]:
        return self.rows.to_dict("records")


def sample_indices(total: int, k: int, rng: np.random.Generator) -> np.ndarray:
    """``k`` distinct indices of ``range(total)``, uniformly, sorted; memory ∝ k, never ∝ total
    (numpy's ``choice`` without replacement may permute the whole range)."""
    if total <= PERMUTATION_MAX:
        return np.sort(rng.choice(total, k, replace=False))
    chosen = np.empty(0, np.int64)
    while len(chosen) < k:  # k <= total / 10 here, so a few rounds at most
        chosen = np.union1d(chosen, rng.integers(0, total, size=2 * (k - len(chosen))))
    return np.sort(rng.choice(chosen, k, replace=False))


def product_rows(axes: list[tuple[str, list]], sample: int = 0, seed: int = 0) -> pd.DataFrame:
    """The Cartesian product of ``axes`` ((column, values), outermost first) as one row per
    member, or a seeded uniform ``sample`` of it without replacement."""
    shape = tuple(len(values) for _, values in axes)
    total = math.prod(shape)
    if sample and sample < total:
        index = sample_indices(total, sample, np.random.default_rng(seed))
    else:
        index = np.arange(total)
    coords = np.unravel_index(index, shape)
    columns = {}
    for (name, values), c in zip(axes, coords):
        kind = object if any(isinstance(v, str) for v in values) else None
        columns[name] = np.asarray(values, dtype=kind)[c]
    return pd.DataFrame(columns)


@functools.lru_cache(maxsize=4096)
def _faults(spec: str, onset: float, spacing: float, size: int, n_rotors: int) -> Faults:
    return FaultSet.parse(spec, n_rotors).to_faults(onset, spacing, size)


def fault_entries(faults, n_rotors: int) -> int:
    """Fault entries per member: the longest fault set (at least 1)."""
    return max([len(FaultSet.parse(f, n_rotors)) for f in faults] + [1])


def scenarios(flight: Flight, vehicle: VehicleParams, rows: pd.DataFrame, size: int) -> Scenario:
    """Stacked scenarios (leading axis = rows); ``size`` fault entries per member."""
    n = len(rows)
    onset = rows["onset_s"].to_numpy(float)
    faults = [
        _faults(f, o, flight.fault_spacing, size, vehicle.n_rotors)
        for f, o in zip(rows["faults"], onset)
    ]
    gust = np.zeros((n, 3))
    gust[:, 0] = rows["gust_m_s"].to_numpy(float)
    gust[:, 1:] = flight.gust_lateral
    wind = Wind(
        shear_w20=rows["shear_w20"].to_numpy(float),
        shear_z0_ft=np.full(n, Wind().shear_z0_ft),
        direction=np.zeros(n),
        gust_amplitude=gust,
        gust_onset=onset + flight.gust_delay,
        gust_duration=np.full(n, flight.gust_duration),
        turbulence_w20=rows["turbulence_w20"].to_numpy(float),
        airspeed_floor=np.full(n, Wind().airspeed_floor),
    )
    commands = (
        CommandSchedule.hold(altitude=flight.altitude)
        if flight.manoeuvre == "hold"
        else CommandSchedule.step_manoeuvre(flight.duration, flight.altitude)
    )
    template = Scenario(
        commands=commands,
        faults=faults[0],
        wind=Wind(),
        initial=initial_state(vehicle, position=(0.0, 0.0, flight.altitude)),
        window_edges=np.array([0.0, 1.0, flight.duration]),
        duration=flight.duration,
        dt=flight.dt,
    )
    batch = jax.tree.map(lambda x: np.broadcast_to(np.asarray(x), (n,) + np.shape(x)), template)
    stacked_faults = jax.tree.map(lambda *xs: np.stack(xs), *faults)
    edges = np.stack([np.zeros(n), onset, np.full(n, flight.duration)], axis=1)
    inertia = np.repeat(rows["inertia_scale"].to_numpy(float)[:, None], 3, axis=1)
    sensors = stack_presets(list(rows["sensors"])) if flight.sensing else None
    return dataclasses.replace(
        batch,
        faults=stacked_faults,
        wind=wind,
        window_edges=edges,
        mass_scale=rows["mass_scale"].to_numpy(float),
        inertia_scale=inertia,
        thrust_scale=rows["thrust_scale"].to_numpy(float),
        motor_lag_scale=rows["motor_lag_scale"].to_numpy(float),
        sensors=sensors,
    )


def hover_mass_scale(mass_scale, thrust_scale):
    """The mass scale at which the model vehicle hovers as the flown one does: rotors of
    ``thrust_scale`` × the thrust and torque carry ``mass_scale`` as the model's carry
    ``mass_scale / thrust_scale`` (the controllability index's input)."""
    return np.asarray(mass_scale, float) / np.asarray(thrust_scale, float)


def keys(seed: int, realisation, stream: int = 0) -> np.ndarray:
    """(n, 2) turbulence keys fold_in(PRNGKey(seed), stream + realisation) (module docstring)."""
    base = jax.random.PRNGKey(seed)
    index = np.asarray(realisation, dtype=np.int64)
    table = {r: np.asarray(jax.random.fold_in(base, stream + int(r))) for r in np.unique(index)}
    return np.stack([table[r] for r in index]) if len(index) else np.zeros((0, 2), np.uint32)


def sharded(ens: Ensemble, what: str = "the ensemble") -> Ensemble:
    """``ens`` with its members spread over every device of a multi-process job
    (``hexajax.sharding.member_devices``; the computations follow the placement); unchanged in
    one process."""
    from hexajax import sharding

    devices = sharding.member_devices()
    if devices == 1:
        return ens
    if ens.size % devices:
        raise ConfigError(
            f"{what}: {ens.size} members do not split evenly over {devices} "
            f"devices; use a multiple of {devices}"
        )
    scenario, keys = sharding.shard_members((ens.scenario, ens.keys))
    return dataclasses.replace(ens, scenario=scenario, keys=keys)


def uses_sensors(presets) -> bool:
    """Whether an ensemble over these sensor presets needs the sensor model."""
    return any(p != "ideal" for p in presets)


def build(
    flight: Flight, vehicle: VehicleParams, rows: pd.DataFrame, key_table, fault_sets=None
) -> Ensemble:
    """The ensemble of ``rows`` (columns AXES) with their (n, 2) keys; fault entries per member
    from ``fault_sets`` if given (so that ensembles of other rows stack alike), else the rows."""
    size = fault_entries(
        rows["faults"].unique() if fault_sets is None else fault_sets, vehicle.n_rotors
    )
    return Ensemble(scenarios(flight, vehicle, rows, size), np.asarray(key_table), rows)
