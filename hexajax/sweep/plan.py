"""The members of a sweep: the Cartesian product of its axes (or a seeded uniform sample of it),
one row per flight, and the stacked scenarios of any subset of rows.

Row order is controllers outermost, then faults, onsets, turbulence, gust, shear, seeds, mass,
inertia: each controller's rows are contiguous, so chunks never mix controller kinds. Every
member with the same seed index shares its turbulence key whatever the other axes (common
random numbers: controllers and fault cases are compared in the same air).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import numpy as np
import pandas as pd

from hexajax import fault_sets
from hexajax.analysis import fault_set_acai
from hexajax.dynamics import initial_state
from hexajax.faults import Faults
from hexajax.scenario import CommandSchedule, Scenario
from hexajax.vehicle import VehicleParams
from hexajax.wind import Wind

ALTITUDE = 10.0  # [m]
GUST_DELAY = 0.5  # [s] gust onset after the first fault
GUST_DURATION = 1.0  # [s]


def _axes(cfg):
    return [("controller", [c.name for c in cfg.controllers]), ("faults", list(cfg.faults)),
            ("onset_s", list(cfg.onsets)), ("turbulence_w20", list(cfg.turbulence)),
            ("gust_m_s", list(cfg.gust)), ("shear_w20", list(cfg.shear)),
            ("seed", list(range(cfg.seeds))), ("mass_scale", list(cfg.mass_scale)),
            ("inertia_scale", list(cfg.inertia_scale))]  # fmt: skip


def fault_class(spec: str, n_rotors: int = 6) -> str:
    """'none', or the fault kinds with counts, e.g. '1×F1', '2×F1', '1×F1+1×F2'."""
    kinds = []
    for e in fault_sets.parse(spec, n_rotors):
        kinds.append("F4" if e["reversed"] else "F3" if e["offset"] < 0
                     else "F1" if e["alpha"] == 0 else "F2")  # fmt: skip
    if not kinds:
        return "none"
    return "+".join(f"{kinds.count(k)}×{k}" for k in sorted(set(kinds)))


def _describe(spec: str, n_rotors: int) -> dict:
    entries = fault_sets.parse(spec, n_rotors)
    rotors = [e["motor"] for e in entries]
    partial = [e["alpha"] for e in entries if 0 < e["alpha"] < 1]
    return dict(fault_class=fault_class(spec, n_rotors), n_faults=len(entries),
                rotor_a=rotors[0] if rotors else 0, rotor_b=rotors[1] if len(rotors) > 1 else 0,
                alpha=min(partial) if partial else np.nan)  # fmt: skip


PERMUTATION_MAX = 10_000_000  # products up to this are sampled as before (same members)


def sample_indices(total: int, k: int, rng: np.random.Generator) -> np.ndarray:
    """``k`` distinct indices of ``range(total)``, uniformly, sorted; memory ∝ k, never ∝ total
    (numpy's ``choice`` without replacement may permute the whole range)."""
    if total <= PERMUTATION_MAX:
        return np.sort(rng.choice(total, k, replace=False))
    chosen = np.empty(0, np.int64)
    while len(chosen) < k:  # k <= total / 10 here, so a few rounds at most
        chosen = np.union1d(chosen, rng.integers(0, total, size=2 * (k - len(chosen))))
    return np.sort(rng.choice(chosen, k, replace=False))


def members(cfg, vehicle: VehicleParams) -> pd.DataFrame:
    """One row per member: ``member`` (0..N−1), the axis values, fault description, and the
    controllability index of the fully developed faults (``acai_no_yaw``, ``feasible``)."""
    axes = _axes(cfg)
    shape = tuple(len(v) for _, v in axes)
    total = math.prod(shape)
    if cfg.sample and cfg.sample < total:
        index = sample_indices(total, cfg.sample, np.random.default_rng(cfg.seed))
    else:
        index = np.arange(total)
    coords = np.unravel_index(index, shape)
    frame = pd.DataFrame({name: np.asarray(values, dtype=object if name in ("controller", "faults")
                                            else None)[c]
                          for (name, values), c in zip(axes, coords)})  # fmt: skip
    described = pd.DataFrame([_describe(f, vehicle.n_rotors) for f in cfg.faults],
                             index=list(cfg.faults))  # fmt: skip
    frame = frame.join(described, on="faults")
    acai = {(f, m): fault_set_acai(f, dataclasses.replace(vehicle, mass=vehicle.mass * m))
            for f in cfg.faults for m in cfg.mass_scale}  # fmt: skip
    pairs = list(zip(frame["faults"], frame["mass_scale"]))
    frame["acai_no_yaw"] = [acai[p][0] for p in pairs]
    frame["feasible"] = [acai[p][1] for p in pairs]
    frame.insert(0, "member", np.arange(len(frame)))
    return frame


@functools.lru_cache(maxsize=4096)
def _faults(spec: str, onset: float, spacing: float, size: int, n_rotors: int) -> Faults:
    return fault_sets.to_faults(spec, onset, spacing, size, n_rotors)


def fault_entries(cfg) -> int:
    return max(len(fault_sets.parse(f, cfg.vehicle.n_rotors)) for f in cfg.faults) or 1


def scenarios(cfg, vehicle: VehicleParams, rows: pd.DataFrame) -> Scenario:
    """Stacked scenarios (leading axis = rows) of the given member rows."""
    n, size = len(rows), fault_entries(cfg)
    onset = rows["onset_s"].to_numpy(float)
    faults = [_faults(f, o, cfg.fault_spacing, size, vehicle.n_rotors)
              for f, o in zip(rows["faults"], onset)]  # fmt: skip
    gust = np.zeros((n, 3))
    gust[:, 0] = rows["gust_m_s"].to_numpy(float)
    wind = Wind(
        shear_w20=rows["shear_w20"].to_numpy(float),
        shear_z0_ft=np.full(n, Wind().shear_z0_ft),
        direction=np.zeros(n),
        gust_amplitude=gust,
        gust_onset=onset + GUST_DELAY,
        gust_duration=np.full(n, GUST_DURATION),
        turbulence_w20=rows["turbulence_w20"].to_numpy(float),
        airspeed_floor=np.full(n, Wind().airspeed_floor),
    )
    template = Scenario(
        commands=(
            CommandSchedule.hold(altitude=ALTITUDE)
            if cfg.manoeuvre == "hold"
            else CommandSchedule.step_manoeuvre(cfg.duration, ALTITUDE)
        ),  # fmt: skip
        faults=faults[0],
        wind=Wind(),
        initial=initial_state(vehicle, position=(0.0, 0.0, ALTITUDE)),
        window_edges=np.array([0.0, 1.0, cfg.duration]),
        duration=cfg.duration,
        dt=cfg.dt,
    )
    batch = jax.tree.map(lambda x: np.broadcast_to(np.asarray(x), (n,) + np.shape(x)), template)
    stacked_faults = jax.tree.map(lambda *xs: np.stack(xs), *faults)
    edges = np.stack([np.zeros(n), onset, np.full(n, cfg.duration)], axis=1)
    inertia = np.repeat(rows["inertia_scale"].to_numpy(float)[:, None], 3, axis=1)
    return dataclasses.replace(batch, faults=stacked_faults, wind=wind, window_edges=edges,
                               mass_scale=rows["mass_scale"].to_numpy(float),
                               inertia_scale=inertia)  # fmt: skip


def keys(cfg, rows: pd.DataFrame) -> np.ndarray:
    """(n, 2) turbulence keys: fold_in(PRNGKey(seed), seed index) — shared across other axes."""
    base = jax.random.PRNGKey(cfg.seed)
    table = np.stack([np.asarray(jax.random.fold_in(base, s)) for s in range(cfg.seeds)])
    return table[rows["seed"].to_numpy(int)]


def scenario_of(cfg, vehicle: VehicleParams, row) -> tuple[Scenario, np.ndarray]:
    """The (unstacked) scenario and key of one member row, e.g. to fly it with recording."""
    rows = pd.DataFrame([row]) if not isinstance(row, pd.DataFrame) else row
    batch = scenarios(cfg, vehicle, rows)
    return jax.tree.map(lambda x: x[0], batch), keys(cfg, rows)[0]
