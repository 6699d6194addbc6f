"""The members of a sweep: the Cartesian product of its axes (or a seeded uniform sample of it),
one row per flight, and the stacked scenarios of any subset of rows (``hexajax.ensemble``).

Row order is controllers outermost, then faults, onsets, turbulence, gust, shear, seeds, mass,
inertia, sensors: each controller's rows are contiguous, so chunks never mix controller kinds. Every
member with the same seed index shares its turbulence key whatever the other axes (common
random numbers: controllers and fault cases are compared in the same air).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd

from hexajax import ensemble
from hexajax.analysis import fault_set_acai
from hexajax.fault_sets import FaultSet
from hexajax.scenario import Scenario
from hexajax.vehicle import VehicleParams


def flight(cfg) -> ensemble.Flight:
    return ensemble.Flight(
        duration=cfg.duration,
        dt=cfg.dt,
        fault_spacing=cfg.fault_spacing,
        manoeuvre=cfg.manoeuvre,
        sensing=ensemble.uses_sensors(cfg.sensors),
    )


def _axes(cfg):
    values = [
        list(cfg.faults),
        list(cfg.onsets),
        list(cfg.turbulence),
        list(cfg.gust),
        list(cfg.shear),
        list(range(cfg.seeds)),
        list(cfg.mass_scale),
        list(cfg.inertia_scale),
        list(cfg.thrust_scale),
        list(cfg.motor_lag_scale),
        list(cfg.sensors),
    ]
    return [("controller", [c.name for c in cfg.controllers]), *zip(ensemble.AXES, values)]


def fault_class(spec: str, n_rotors: int = 6) -> str:
    """'none', or the fault kinds with counts, e.g. '1×F1', '2×F1', '1×F1+1×F2'."""
    return FaultSet.parse(spec, n_rotors).fault_class


def _describe(spec: str, n_rotors: int) -> dict:
    fs = FaultSet.parse(spec, n_rotors)
    rotors = fs.rotors
    partial = [e["alpha"] for e in fs.entries if 0 < e["alpha"] < 1]
    return dict(
        fault_class=fs.fault_class,
        n_faults=len(fs),
        rotor_a=rotors[0] if rotors else 0,
        rotor_b=rotors[1] if len(rotors) > 1 else 0,
        alpha=min(partial) if partial else np.nan,
    )


def members(cfg, vehicle: VehicleParams) -> pd.DataFrame:
    """One row per member: ``member`` (0..N−1), the axis values, fault description, and the
    controllability index of the fully developed faults (``acai_no_yaw``, ``feasible``)."""
    frame = ensemble.product_rows(_axes(cfg), cfg.sample, cfg.seed)
    described = pd.DataFrame(
        [_describe(f, vehicle.n_rotors) for f in cfg.faults], index=list(cfg.faults)
    )
    frame = frame.join(described, on="faults")
    hover = ensemble.hover_mass_scale(frame["mass_scale"], frame["thrust_scale"])
    pairs = list(zip(frame["faults"], hover))
    acai = {
        (f, m): fault_set_acai(f, dataclasses.replace(vehicle, mass=vehicle.mass * m))
        for f, m in set(pairs)
    }
    frame["acai_no_yaw"] = [acai[p][0] for p in pairs]
    frame["feasible"] = [acai[p][1] for p in pairs]
    frame.insert(0, "member", np.arange(len(frame)))
    return frame


def scenarios(cfg, vehicle: VehicleParams, rows: pd.DataFrame) -> Scenario:
    """Stacked scenarios (leading axis = rows) of the given member rows."""
    size = ensemble.fault_entries(cfg.faults, vehicle.n_rotors)
    return ensemble.scenarios(flight(cfg), vehicle, rows, size)


def keys(cfg, rows: pd.DataFrame) -> np.ndarray:
    """(n, 2) turbulence keys, shared across every axis but the seed (``hexajax.ensemble``)."""
    return ensemble.keys(cfg.seed, rows["seed"])


def scenario_of(cfg, vehicle: VehicleParams, row) -> tuple[Scenario, np.ndarray]:
    """The (unstacked) scenario and key of one member row, e.g. to fly it with recording."""
    import jax

    rows = pd.DataFrame([row]) if not isinstance(row, pd.DataFrame) else row
    batch = scenarios(cfg, vehicle, rows)
    return jax.tree.map(lambda x: x[0], batch), keys(cfg, rows)[0]
