"""Scenario ensembles for tuning: fault sets × onset times × wind levels × seeds × mass/inertia ×
sensor presets, built by the shared ensemble layer (``hexajax.ensemble``).

Every member flies the same manoeuvre from hover at 10 m (attitude steps before and after the
faults, so the cost rewards both command tracking and fault rejection) and has its own fixed
noise key — turbulence and sensor noise — (common random numbers: the cost is a deterministic
function of the gains); the splits never share a key, so the test split flies unseen seeds.
Metric windows are [0, first onset, duration]: index 1 is before the faults, index 2 after.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd

from hexajax import ensemble
from hexajax.ensemble import Ensemble
from hexajax.fields import declared
from hexajax.schema import (
    GUST_MAX,
    PATTERNS_ACCEPTED,
    SHEAR_MAX,
    number_list,
    parse_patterns,
    scale_list,
    turbulence_list,
)
from hexajax.sensors import parse_presets
from hexajax.vehicle import VehicleParams

SPLITS = ("train", "validation", "test")
SPLIT_SEED_STRIDE = 1_000_003  # keys of different splits never coincide

__all__ = ["SPLITS", "Ensemble", "Flight", "SplitSpec", "build"]


@dataclasses.dataclass(frozen=True)
class SplitSpec:
    """The axes of one split; members are their Cartesian product (``[train]``,
    ``[validation]``, ``[test]`` of a tune config with ``envelope = false``)."""

    faults: tuple[str, ...] = declared(
        (), doc="required", parse=parse_patterns, accepted=PATTERNS_ACCEPTED
    )
    onsets: tuple[float, ...] = number_list(
        (1.5,), 0.0, 120.0, "s", "first fault (<= duration - 1 s)"
    )
    turbulence: tuple[float, ...] = turbulence_list("light")
    seeds: int = declared(1, 1, 1000, doc="turbulence seeds per case")
    mass_scale: tuple[float, ...] = scale_list("mass")
    inertia_scale: tuple[float, ...] = scale_list("inertia")
    thrust_scale: tuple[float, ...] = scale_list("rotor thrust and torque coefficients")
    motor_lag_scale: tuple[float, ...] = scale_list("motor time constant")
    sensors: tuple[str, ...] = declared(
        ("ideal",),
        doc="test: the training sensors and every harsher preset",
        parse=parse_presets,
        accepted="list of ideal | typical | harsh",
    )

    @property
    def size(self) -> int:
        return (
            len(self.faults)
            * len(self.onsets)
            * len(self.turbulence)
            * self.seeds
            * len(self.mass_scale)
            * len(self.inertia_scale)
            * len(self.thrust_scale)
            * len(self.motor_lag_scale)
            * len(self.sensors)
        )


@dataclasses.dataclass(frozen=True)
class Flight:
    """What all members share: length, step, fault spacing, mean wind and gust (``[flight]``
    of a tune config)."""

    duration: float = declared(6.0, 2.0, 120.0, "s", "each member's flight")
    dt: float = declared(0.01, 1e-3, 0.05, "s", "time step; duration is whole steps of it")
    fault_spacing: float = declared(1.0, 0.0, 60.0, "s", "between the faults of a multi-fault set")
    shear_w20: float = declared(0.0, 0.0, SHEAR_MAX, "m/s (W20)", "mean wind at 20 ft")
    gust_amplitude: tuple[float, ...] = declared(
        (0.0, 0.0, 0.0), -GUST_MAX, GUST_MAX, "m/s", "the 1−cos gust's peak [x, y, z]", length=3
    )
    gust_delay: float = declared(0.5, 0.0, 60.0, "s", "gust onset after the first fault")
    gust_duration: float = declared(1.0, 0.0, 60.0, "s", "the gust's rise time", lo_open=True)

    def shared(self, sensing: bool = False) -> ensemble.Flight:
        return ensemble.Flight(
            duration=self.duration,
            dt=self.dt,
            fault_spacing=self.fault_spacing,
            manoeuvre="steps",
            gust_delay=self.gust_delay,
            gust_duration=self.gust_duration,
            gust_lateral=(self.gust_amplitude[1], self.gust_amplitude[2]),
            sensing=sensing,
        )


def build(spec, flight: Flight, vehicle: VehicleParams, seed: int, split: str) -> Ensemble:
    """All members of one split (a SplitSpec's product, or an envelope split's draws and, for
    the test split, its corners). Keys: fold_in(PRNGKey(seed), split offset + member index)."""
    stream = SPLITS.index(split) * SPLIT_SEED_STRIDE
    if hasattr(spec, "spec"):  # tuning.config.EnvelopeSplit
        from tuning import envelope

        env = spec.spec.envelope
        rows = envelope.draw(env, spec.spec.count(split), seed, stream)
        if spec.spec.with_corners(split):
            rows = pd.concat([rows, envelope.corners(env)], ignore_index=True)
            rows["seed"] = np.arange(len(rows))
        return envelope.build(flight.shared(), vehicle, rows, seed, stream, split)
    axes = [
        ("faults", list(spec.faults)),
        ("onset_s", list(spec.onsets)),
        ("turbulence_w20", list(spec.turbulence)),
        ("gust_m_s", [flight.gust_amplitude[0]]),
        ("shear_w20", [flight.shear_w20]),
        ("seed", list(range(spec.seeds))),
        ("mass_scale", list(spec.mass_scale)),
        ("inertia_scale", list(spec.inertia_scale)),
        ("thrust_scale", list(spec.thrust_scale)),
        ("motor_lag_scale", list(spec.motor_lag_scale)),
        ("sensors", list(spec.sensors)),
    ]
    rows = ensemble.product_rows(axes)
    rows.insert(0, "split", split)
    keys = ensemble.keys(seed, np.arange(len(rows)), stream)
    sensing = ensemble.uses_sensors(spec.sensors)
    return ensemble.build(flight.shared(sensing), vehicle, rows, keys)
