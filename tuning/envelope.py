"""An uncertainty envelope, declared once: the ranges a vehicle is expected to fly in (sensing,
airframe error, faults, wind), from which tuning and certification draw their members.

Members are drawn by a scrambled Sobol sequence whose axes are then decorrelated (``spread``: low
discrepancy, N members cover the box more evenly than N random draws, so a small training set
still sees the envelope's edges, and no two axes are paired). Each draw ``stream`` (train,
validation, test, certification) gets its own scramble and its own noise keys, so the splits
share no member. ``corners`` adds the envelope's extremes:
the worst combination of each airframe bound with each sensor preset and the strongest wind,
where the mean-optimal gains fail first.

Default envelope of a noise-aware tune (``DEFAULT``), with the reason for each range:

- sensors typical to harsh: typical is what the presets model for a flying vehicle, harsh the
  doubled noise and latency of a worse IMU mount or a slower ESC; gains that hold only at one
  preset crash at the other (the trade-off study of docs/robust_tuning.md).
- inertia ×0.7 to ×1.3: an airframe's inertia is rarely known better than ±30 % without a
  swing test (payloads, battery placement), and the TDC's stability depends on B·B̂⁻¹.
- mass ×0.9 to ×1.1: a battery or payload change.
- rotor thrust ×1 and motor time constant ×1: a point by default (the [vehicle]'s rotors and
  motors as given); ``hexajax identify``'s envelope sets them to its fit's ± k σ. These two
  vehicle axes take a dimension of the sampler only when their range is not a point, so that an
  envelope without them draws exactly the members it drew before they existed.
- faults: the single F1 and F2 (50 %) failures of each rotor: what a hexacopter is expected
  to survive (double failures are infeasible for some pairs; declare them explicitly).
- onset 1.5 to 2.5 s after the start of the manoeuvre; Dryden W20 0 to 15.4 m/s (calm to
  moderate, MIL-F-8785C's 30 kt); a lateral 1−cos gust of 0 to 3 m/s; shear W20 0 to 5 m/s.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pandas as pd
from scipy.stats import qmc

from hexajax import ensemble, fault_sets
from hexajax.ensemble import Ensemble
from hexajax.fields import declared, specs
from hexajax.schema import PATTERNS_ACCEPTED, parse_patterns
from hexajax.sensors import parse_presets
from hexajax.vehicle import VehicleParams

# Ranges: (low, high) of each continuous axis; the columns of hexajax.ensemble.AXES they fill.
CONTINUOUS = (
    "onset_s",
    "turbulence_w20",
    "gust_m_s",
    "shear_w20",
    "mass_scale",
    "inertia_scale",
    "thrust_scale",
    "motor_lag_scale",
)
# Drawn only when their range is not a point (module docstring): the sampler's other dimensions,
# and so every envelope declared before them, draw as they did.
VEHICLE_AXES = ("thrust_scale", "motor_lag_scale")


def _interval(table, key, where, spec) -> tuple[float, float]:
    from hexajax.errors import ConfigError
    from hexajax.schema import show

    value = table[key]
    if (
        not isinstance(value, list)
        or len(value) != 2
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    ):
        raise ConfigError(f"{where}{key}: expected [low, high], got {show(value)}")
    lo, hi = (float(v) for v in value)
    if not (spec.lo <= lo <= hi <= spec.hi):
        raise ConfigError(
            f"{where}{key}: expected {spec.lo:g} <= low <= high <= {spec.hi:g}, got {show(value)}"
        )
    return lo, hi


def _range(default: tuple[float, float], lo: float, hi: float, unit: str, doc: str):
    """A continuous axis: [low, high] within the physical bounds lo, hi (beyond them a typing
    error, not an envelope)."""
    accepted = f"[low, high], {lo:g} <= low <= high <= {hi:g}"
    return declared(default, lo, hi, unit, doc, parse=_interval, accepted=accepted)


@dataclasses.dataclass(frozen=True)
class Envelope:
    """Ranges (low, high) of each continuous axis and the choices of each categorical one."""

    faults: tuple[str, ...] = declared(
        (),
        doc="[] (the default): every single F1 and F2 at 50 % of the vehicle's rotors",
        parse=parse_patterns,
        accepted=PATTERNS_ACCEPTED,
    )
    sensors: tuple[str, ...] = declared(
        ("typical", "harsh"), parse=parse_presets, accepted="list of ideal | typical | harsh"
    )
    onset_s: tuple[float, float] = _range((1.5, 2.5), 0.0, 1e4, "s", "first fault's onset")
    turbulence_w20: tuple[float, float] = _range(
        (0.0, 15.4), 0.0, 30.0, "m/s", "Dryden intensity W20"
    )
    gust_m_s: tuple[float, float] = _range(
        (0.0, 3.0), 0.0, 20.0, "m/s", "1−cos gust amplitude along x"
    )
    shear_w20: tuple[float, float] = _range((0.0, 5.0), 0.0, 30.0, "m/s", "mean wind at 20 ft")
    mass_scale: tuple[float, float] = _range((0.9, 1.1), 0.5, 2.0, "flown / model", "mass")
    inertia_scale: tuple[float, float] = _range(
        (0.7, 1.3), 0.5, 2.0, "flown / model", "inertia, all axes"
    )
    thrust_scale: tuple[float, float] = _range(
        (1.0, 1.0), 0.5, 2.0, "flown / model", "rotor thrust and torque coefficients"
    )
    motor_lag_scale: tuple[float, float] = _range(
        (1.0, 1.0), 0.5, 2.0, "flown / model", "motor time constant"
    )

    def ranges(self) -> dict:
        return {name: getattr(self, name) for name in CONTINUOUS}

    def as_table(self) -> dict:
        """The ``[envelope]`` table that reads back as this envelope."""
        table = {name: list(map(float, r)) for name, r in self.ranges().items()}
        return table | {"faults": list(self.faults), "sensors": list(self.sensors)}


def default_faults(n_rotors: int = 6) -> tuple[str, ...]:
    """Every single F1 and every single F2 at 50 % of an n-rotor vehicle."""
    return tuple(fault_sets.single("F1", n_rotors)) + tuple(
        f"F2:{i}:0.5" for i in range(1, n_rotors + 1)
    )


def for_vehicle(env: Envelope, n_rotors: int) -> Envelope:
    """``env`` with its default fault list filled in for ``n_rotors``."""
    return env if env.faults else dataclasses.replace(env, faults=default_faults(n_rotors))


DEFAULT = for_vehicle(Envelope(), 6)
# Physical bounds of each range (from its declaration; beyond them a typing error).
LIMITS = {name: (spec.lo, spec.hi) for name, spec in specs(Envelope).items() if name in CONTINUOUS}
MEMBER_KEYS = ("train", "validation", "test")  # member counts drawn per split
DEFAULT_MEMBERS = {"train": 32, "validation": 16, "test": 64}
MAX_MEMBERS = 8192


def _count(split: str):
    return declared(DEFAULT_MEMBERS[split], 1, MAX_MEMBERS, doc=f"members drawn for {split}")


@dataclasses.dataclass(frozen=True)
class Draws:
    """The ``[envelope]`` keys of an ``EnvelopeSpec``: members per split and the corners."""

    train: int = _count("train")
    validation: int = _count("validation")
    test: int = _count("test")
    corners: bool = declared(True, doc="the test split and the certification add the corners")
    # On by default: the certificate judges the corners, and training on them is what made the
    # README's robust tune certify (90.5 % → 96.5 % of 608 members, docs/robust_tuning.md).
    train_corners: bool = declared(
        True, doc="the training split flies the corners too (when corners)"
    )


ENVELOPE_KEYS, DRAWS_KEYS = set(specs(Envelope)), set(specs(Draws))
KEYS = ENVELOPE_KEYS | DRAWS_KEYS


@dataclasses.dataclass(frozen=True)
class EnvelopeSpec:
    """An envelope and how many members each tuning split draws from it (the test split and
    the certification add the corners when ``corners``, the training split when
    ``train_corners``: the extremes where stiffer gains fail first, trained on instead of only
    judged)."""

    envelope: Envelope = DEFAULT
    members: tuple[tuple[str, int], ...] = tuple(DEFAULT_MEMBERS.items())
    corners: bool = True
    train_corners: bool = True

    def count(self, split: str) -> int:
        return dict(self.members)[split]

    def with_corners(self, split: str) -> bool:
        return self.corners and (
            split in ("test", "certify") or (split == "train" and self.train_corners)
        )

    def as_table(self) -> dict:
        """The ``[envelope]`` table that reads back as this spec."""
        flags = {"corners": self.corners, "train_corners": self.train_corners}
        return self.envelope.as_table() | dict(self.members) | flags


def read(
    table: dict,
    duration: float,
    n_rotors: int,
    spacing: float = 1.0,
    path: str = "envelope.",
    base: EnvelopeSpec = EnvelopeSpec(),
) -> EnvelopeSpec:
    """An ``[envelope]`` table over ``base`` (one-line ConfigErrors naming the key)."""
    from hexajax import schema
    from hexajax.errors import ConfigError
    from hexajax.schema import POST_FAULT_MIN_S, check_keys, show

    if not isinstance(table, dict):
        raise ConfigError(f"{path.rstrip('.')}: expected a table, got {show(table)}")
    check_keys(table, KEYS, path)
    env = base.envelope
    if env.faults == default_faults(6) and n_rotors != 6:  # the default, for this vehicle
        env = dataclasses.replace(env, faults=default_faults(n_rotors))
    given = {k: v for k, v in table.items() if k in ENVELOPE_KEYS}
    env = schema.read(given, Envelope, path, base=env)
    if "faults" in table:
        faults = []
        for pattern in env.faults:
            try:
                faults += fault_sets.expand(pattern, n_rotors)
            except (fault_sets.FaultSpecError, TypeError) as e:
                raise ConfigError(f"{path}faults: {e}") from None
        env = dataclasses.replace(env, faults=tuple(dict.fromkeys(faults)))  # canonical, once
    latest = env.onset_s[1] + spacing * max(
        len(fault_sets.parse(f, n_rotors)) - 1 for f in env.faults
    )
    if latest > duration - POST_FAULT_MIN_S:
        raise ConfigError(
            f"{path}onset_s: the last fault starts at {latest:g} s, less than "
            f"{POST_FAULT_MIN_S:g} s before the flight ends ({duration:g} s)"
        )
    draws = Draws(**dict(base.members), corners=base.corners, train_corners=base.train_corners)
    given = {k: v for k, v in table.items() if k in DRAWS_KEYS}
    draws = schema.read(given, Draws, path, base=draws)
    members = tuple((split, getattr(draws, split)) for split in MEMBER_KEYS)
    return EnvelopeSpec(env, members, draws.corners, draws.train_corners)


def check_controllable(env: Envelope, vehicle: VehicleParams, path: str = "envelope.") -> None:
    """Refuse, before anything flies, an envelope none of whose fault sets leaves hover
    controllable at any of its masses (ACAI with yaw given up > 0 at the lightest): a
    certificate is over controllable members only, and such an envelope has none."""
    from hexajax.analysis import fault_set_acai
    from hexajax.errors import ConfigError

    lightest = float(ensemble.hover_mass_scale(env.mass_scale[0], env.thrust_scale[1]))
    light = dataclasses.replace(vehicle, mass=vehicle.mass * lightest)
    if not any(fault_set_acai(f, light)[1] for f in env.faults):
        shown = ", ".join(env.faults[:3]) + (", …" if len(env.faults) > 3 else "")
        raise ConfigError(
            f"{path}faults: no fault set ({shown}) leaves hover controllable (ACAI "
            f"with yaw given up <= 0 even at mass x{lightest:g} of the rotors' thrust): no "
            "member could be certified; declare a controllable fault "
            "set"
        )


def spread(n: int, dims: int, rng: np.random.Generator) -> np.ndarray:
    """(n, dims) points in [0, 1)^dims: a scrambled Sobol sequence whose columns are then
    decorrelated by reordering (Owen's correlation control, 1994).

    Scrambled Sobol alone is low discrepancy, but with n = 32 points in 8 dimensions its pairs
    still correlate at |r| ≈ 0.38 (median over seeds of the worst pair; the earlier Halton
    sequence's mass and inertia bases reached 0.68): a small training set would pair, say, heavy
    with stiff. Each column's values are kept (so each axis stays stratified) and only their
    order among members changes, until no pair correlates: worst pair |r| 0.03 at 32 points,
    0.0005 at 1,024, where hardly a value moves and the centred discrepancy is unchanged
    (experiments/envelope_correlation.py).
    """
    sobol = qmc.Sobol(dims, scramble=True, seed=rng)
    u = sobol.random_base2(max(int(np.ceil(np.log2(max(n, 2)))), 1))[:n]
    return decorrelated(u)


def decorrelated(u: np.ndarray, sweeps: int = 3) -> np.ndarray:
    """``u`` with each column's values reordered so that no two columns' ranks correlate: each
    sweep regresses one column's ranks on all the others' and reorders it by the residual."""
    n, dims = u.shape
    if n < dims + 2:
        return u
    ranks = np.argsort(np.argsort(u, axis=0), axis=0).astype(float)
    for _ in range(sweeps):
        for j in range(dims):
            centred = ranks - ranks.mean(axis=0)
            others = np.delete(centred, j, axis=1)
            fit, *_ = np.linalg.lstsq(others, centred[:, j], rcond=None)
            ranks[:, j] = np.argsort(np.argsort(centred[:, j] - others @ fit))
    return np.take_along_axis(np.sort(u, axis=0), ranks.astype(int), axis=0)


def draw(env: Envelope, n: int, seed: int, stream: int) -> pd.DataFrame:
    """``n`` member rows (columns of hexajax.ensemble.AXES) spread over the envelope."""
    drawn = [k for k in CONTINUOUS if k not in VEHICLE_AXES or _width(env, k) > 0]
    u = spread(n, len(drawn) + 2, np.random.default_rng([seed, stream]))

    def choose(column, options):
        return np.asarray(options, dtype=object)[
            np.minimum((column * len(options)).astype(int), len(options) - 1)
        ]

    columns = {"sensors": choose(u[:, 0], env.sensors), "faults": choose(u[:, 1], env.faults)}
    for name in CONTINUOUS:
        lo, hi = getattr(env, name)
        columns[name] = lo + (hi - lo) * u[:, drawn.index(name) + 2] if name in drawn else lo
    columns["seed"] = np.arange(n)
    return pd.DataFrame({name: columns[name] for name in ensemble.AXES})


def _width(env: Envelope, name: str) -> float:
    lo, hi = getattr(env, name)
    return hi - lo


def _bounds(env: Envelope, name: str) -> list[float]:
    """The distinct ends of a range (one where it is a point)."""
    return sorted(set(getattr(env, name)))


def corners(env: Envelope) -> pd.DataFrame:
    """The extremes: every fault set × sensor preset × inertia, mass, rotor thrust and motor
    lag bound (each range's distinct ends), each in the strongest wind of the envelope and at
    its earliest onset."""
    rows: list[dict] = []
    airframe = [_bounds(env, k) for k in ("inertia_scale", "mass_scale", *VEHICLE_AXES)]
    for faults, sensors, inertia, mass, thrust, lag in itertools.product(
        env.faults, env.sensors, *airframe
    ):
        rows.append(
            {
                "faults": faults,
                "onset_s": env.onset_s[0],
                "turbulence_w20": env.turbulence_w20[1],
                "gust_m_s": env.gust_m_s[1],
                "shear_w20": env.shear_w20[1],
                "seed": len(rows),
                "mass_scale": mass,
                "inertia_scale": inertia,
                "thrust_scale": thrust,
                "motor_lag_scale": lag,
                "sensors": sensors,
            }
        )
    return pd.DataFrame(rows, columns=list(ensemble.AXES))


def build(
    flight: ensemble.Flight,
    vehicle: VehicleParams,
    rows: pd.DataFrame,
    seed: int,
    stream: int,
    split: str,
) -> Ensemble:
    """The ensemble of envelope ``rows``; member i's noise key is
    fold_in(PRNGKey(seed), stream + its ``seed`` column) (``hexajax.ensemble.keys``)."""
    rows = rows.copy()
    rows.insert(0, "split", split)
    keys = ensemble.keys(seed, rows["seed"].to_numpy(), stream)
    sensing = ensemble.uses_sensors(rows["sensors"].unique())
    return ensemble.build(dataclasses.replace(flight, sensing=sensing), vehicle, rows, keys)
