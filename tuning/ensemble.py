"""Scenario ensembles for tuning: fault sets × onset times × wind levels × seeds × mass/inertia.

Every member flies the same manoeuvre from hover at 10 m (attitude steps before and after the
faults, so the cost rewards both command tracking and fault rejection) and has its own fixed
turbulence key (common random numbers: the cost is a deterministic function of the gains).
Metric windows are [0, first onset, duration]: index 1 is before the faults, index 2 after.
"""

from __future__ import annotations

import dataclasses
import itertools

import jax
import numpy as np

from hexajax import fault_sets
from hexajax.dynamics import initial_state
from hexajax.rollout import stack
from hexajax.scenario import CommandSchedule, Scenario
from hexajax.vehicle import VehicleParams
from hexajax.wind import Wind

ALTITUDE = 10.0  # [m]
SPLITS = ("train", "validation", "test")
SPLIT_SEED_STRIDE = 1_000_003  # keys of different splits never coincide


@dataclasses.dataclass(frozen=True)
class SplitSpec:
    """The axes of one split; members are their Cartesian product."""

    faults: tuple[str, ...]
    onsets: tuple[float, ...] = (1.5,)
    turbulence: tuple[float, ...] = (0.0,)  # Dryden W20 [m/s]
    seeds: int = 1  # turbulence seeds per case
    mass_scale: tuple[float, ...] = (1.0,)
    inertia_scale: tuple[float, ...] = (1.0,)

    @property
    def size(self) -> int:
        return (len(self.faults) * len(self.onsets) * len(self.turbulence) * self.seeds
                * len(self.mass_scale) * len(self.inertia_scale))  # fmt: skip


@dataclasses.dataclass(frozen=True)
class Flight:
    """What all members share: length, step, fault spacing, mean wind and gust."""

    duration: float = 6.0
    dt: float = 0.01
    fault_spacing: float = 1.0  # [s] between the faults of a multi-fault set
    shear_w20: float = 0.0  # [m/s]
    gust_amplitude: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [m/s]
    gust_delay: float = 0.5  # [s] gust onset after the first fault
    gust_duration: float = 1.0  # [s]


@dataclasses.dataclass(frozen=True)
class Ensemble:
    """A stacked scenario batch, its (N, 2) keys and one label dict per member."""

    scenario: Scenario
    keys: np.ndarray
    labels: list

    @property
    def size(self) -> int:
        return len(self.labels)


def build(
    spec: SplitSpec, flight: Flight, vehicle: VehicleParams, seed: int, split: str
) -> Ensemble:
    """All members of one split. Keys: fold_in(PRNGKey(seed), split offset + member index)."""
    size = max(len(fault_sets.parse(f, vehicle.n_rotors)) for f in spec.faults)
    commands = CommandSchedule.step_manoeuvre(flight.duration, ALTITUDE)
    initial = initial_state(vehicle, position=(0.0, 0.0, ALTITUDE))
    scenarios, labels = [], []
    cases = itertools.product(spec.faults, spec.onsets, spec.turbulence, range(spec.seeds),
                              spec.mass_scale, spec.inertia_scale)  # fmt: skip
    for fault, onset, w20, s, mass, inertia in cases:
        wind = Wind(
            shear_w20=flight.shear_w20,
            gust_amplitude=np.array(flight.gust_amplitude, dtype=float),
            gust_onset=onset + flight.gust_delay,
            gust_duration=flight.gust_duration,
            turbulence_w20=w20,
        )
        scenarios.append(Scenario(
            commands=commands,
            faults=fault_sets.to_faults(fault, onset, flight.fault_spacing, size,
                                        vehicle.n_rotors),
            wind=wind,
            initial=initial,
            window_edges=np.array([0.0, onset, flight.duration]),
            mass_scale=mass,
            inertia_scale=np.full(3, inertia),
            duration=flight.duration,
            dt=flight.dt,
        ))  # fmt: skip
        labels.append(dict(split=split, faults=fault, onset=onset, turbulence_w20=w20, seed=s,
                           mass_scale=mass, inertia_scale=inertia))  # fmt: skip
    offset = SPLITS.index(split) * SPLIT_SEED_STRIDE
    base = jax.random.PRNGKey(seed)
    keys = np.stack([np.asarray(jax.random.fold_in(base, offset + i)) for i in range(len(labels))])
    return Ensemble(stack(scenarios), keys, labels)
