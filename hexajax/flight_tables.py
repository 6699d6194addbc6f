"""The ``[wind]``, ``[initial]`` and ``[flown]`` tables of a flight config, declared
(hexajax.fields): the config's spelling of a core object (degrees, a turbulence level's name),
its defaults taken from that object, and the conversion to it.

``hexajax.schema.read`` reads each, the config reference (hexajax/reference.py) walks them, and
the inverse (hexajax/config_table.py) writes them back.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from hexajax.control.features import SPEC_ACCEPTED, parse_spec
from hexajax.errors import ConfigError
from hexajax.faults import ABRUPT
from hexajax.fields import SEED_MAX, declared
from hexajax.modes import INTEGRATORS, Integrator
from hexajax.schema import (
    GUST_MAX,
    SHEAR_MAX,
    TURBULENCE_ACCEPTED,
    read_integer,
    read_number,
    read_number_list,
    read_numbers,
    show,
    turbulence_level,
)
from hexajax.wind import Wind

__all__ = [
    "ALTITUDE_MAX",
    "FLOWN_SCALE",
    "MAX_ROTORS",
    "CommandsTable",
    "FaultEntry",
    "FlightSettings",
    "FlownTable",
    "InitialTable",
    "WindTable",
]

ALTITUDE_MAX = 1000.0  # [m] start and commanded altitude (the wind models are for low level)
GUST_NEVER = 1e9  # [s] the latest onset a config can give (TOML has no inf in our reader)
MAX_ROTORS = 12  # [vehicle] layouts of 4 to 12 rotors
FLOWN_SCALE = (0.5, 2.0)  # flown / model mass and inertia (beyond: a typing error)
_CALM = Wind()


def _turbulence(table, key, where, spec) -> float:
    return turbulence_level(table[key], where)


@dataclasses.dataclass(frozen=True)
class WindTable:
    """``[wind]``: shear, a 1−cos gust and Dryden turbulence (docs/physics.md §5). A config
    without it flies the paper's wind (``Wind.paper``); a table starts from calm."""

    shear_w20: float = declared(
        float(_CALM.shear_w20), 0.0, SHEAR_MAX, "m/s", "mean wind at 20 ft (log law)"
    )
    shear_z0_ft: float = declared(
        float(_CALM.shear_z0_ft), 0.0, 10.0, "ft", "surface roughness length", lo_open=True
    )
    direction_deg: float = declared(
        math.degrees(float(_CALM.direction)), -360.0, 360.0, "deg", "heading the wind blows to"
    )
    gust_amplitude: tuple[float, ...] = declared(
        tuple(float(g) for g in _CALM.gust_amplitude),
        -GUST_MAX,
        GUST_MAX,
        "m/s",
        "the 1−cos gust's peak [x, y, z], inertial",
        length=3,
    )
    gust_onset: float = declared(
        float(_CALM.gust_onset), 0.0, GUST_NEVER, "s", "the gust's start (default: never)"
    )
    gust_duration: float = declared(
        float(_CALM.gust_duration), 0.0, 3600.0, "s", "the gust's rise time", lo_open=True
    )
    turbulence: float = declared(
        float(_CALM.turbulence_w20),
        unit="m/s (W20)",
        doc="Dryden intensity",
        parse=_turbulence,
        accepted=TURBULENCE_ACCEPTED,
    )
    airspeed_floor: float = declared(
        float(_CALM.airspeed_floor),
        0.0,
        10.0,
        "m/s",
        "airspeed floor of the frozen turbulence",
        lo_open=True,
    )

    def wind(self) -> Wind:
        return Wind(
            shear_w20=self.shear_w20,
            shear_z0_ft=self.shear_z0_ft,
            direction=math.radians(self.direction_deg),
            gust_amplitude=np.asarray(self.gust_amplitude, dtype=float),
            gust_onset=self.gust_onset,
            gust_duration=self.gust_duration,
            turbulence_w20=self.turbulence,
            airspeed_floor=self.airspeed_floor,
        )


_ZERO3 = (0.0, 0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class InitialTable:
    """``[initial]``: the state the flight starts from (rotors at hover speed)."""

    position: tuple[float, ...] = declared(
        _ZERO3, -1e4, 1e4, "m (z up)", f"altitude z from 0 to {ALTITUDE_MAX:g} m", length=3
    )
    velocity: tuple[float, ...] = declared(_ZERO3, -50.0, 50.0, "m/s", "inertial", length=3)
    euler_deg: tuple[float, ...] = declared(
        _ZERO3, -80.0, 80.0, "deg", "roll, pitch, yaw (ZYX)", length=3
    )
    body_rates: tuple[float, ...] = declared(_ZERO3, -50.0, 50.0, "rad/s", "p, q, r", length=3)

    def __post_init__(self):
        z = self.position[2]
        if not 0.0 <= z <= ALTITUDE_MAX:
            raise ConfigError(
                f"initial.position: altitude must be >= 0 and <= {ALTITUDE_MAX:g} m, got {z!r}"
            )


def _inertia_scale(table, key, where, spec) -> tuple[float, float, float]:
    lo, hi = spec.lo, spec.hi
    if isinstance(table[key], list):
        x, y, z = read_numbers(table, key, where, None, 3, lo, hi)
        return float(x), float(y), float(z)
    scale = read_number(table, key, where, None, lo, hi)
    return scale, scale, scale


@dataclasses.dataclass(frozen=True)
class FlownTable:
    """``[flown]``: the vehicle flown relative to the ``[vehicle]`` the controller assumes (the
    model error of a certification's worst case)."""

    mass_scale: float = declared(1.0, *FLOWN_SCALE, "flown / model", "mass")
    inertia_scale: tuple[float, ...] = declared(
        (1.0, 1.0, 1.0),
        *FLOWN_SCALE,
        unit="flown / model",
        doc="inertia, all axes or [x, y, z]",
        parse=_inertia_scale,
        accepted=f"one number or 3, each >= {FLOWN_SCALE[0]:g} and <= {FLOWN_SCALE[1]:g}",
    )
    thrust_scale: float = declared(
        1.0, *FLOWN_SCALE, "flown / model", "rotor thrust and torque coefficients"
    )
    motor_lag_scale: float = declared(1.0, *FLOWN_SCALE, "flown / model", "motor time constant")


def _motor(table, key, where, spec) -> int:
    return read_integer(table, key, where, None, 1, MAX_ROTORS)


def _rate(table, key, where, spec) -> float:
    rate = table[key]
    if rate == "abrupt":
        return ABRUPT
    if isinstance(rate, (str, bool)):
        raise ConfigError(
            f'{where}{key}: expected "abrupt" or a number > 0 [1/s], got {show(rate)}'
        )
    return read_number(table, key, where, None, 0.0, lo_open=True)


@dataclasses.dataclass(frozen=True)
class FaultEntry:
    """One ``[[faults]]`` entry (docs/physics.md §6): F1 alpha 0, F2 0 < alpha < 1, F3 an
    offset, F4 reversed. A config without ``[[faults]]`` flies the paper's (``Faults.paper``)."""

    motor: int | None = declared(
        None,
        doc="required: the rotor",
        parse=_motor,
        accepted="integer from 1 to the vehicle's rotors",
    )
    onset: float = declared(0.0, 0.0, 3600.0, "s", "within the flight")
    alpha: float = declared(0.0, 0.0, 1.0, doc="remaining effectiveness (0: dead)")
    rate: float = declared(
        ABRUPT,
        unit="1/s",
        doc="the incipient fault's rate",
        parse=_rate,
        accepted='"abrupt" (the default), or a number > 0',
    )
    offset: float = declared(0.0, -1.0, 0.0, doc="thrust offset / (b Ω_max²) (F3)")
    reversed: bool = declared(False, doc="the rotor spins the wrong way (F4)")


def _times(table, key, where, spec) -> tuple[float, ...]:
    values = read_number_list(table, key, where, None, spec.lo, spec.hi)
    if values[0] != 0.0 or np.any(np.diff(values) <= 0):
        raise ConfigError(f"{where}{key}: must start at 0 and increase strictly")
    return tuple(float(v) for v in values)


COMMAND_DEFAULTS = {"altitude": 10.0, "roll_deg": 0.0, "pitch_deg": 0.0, "yaw_deg": 0.0}


def _column(key: str, lo: float, hi: float, unit: str, doc: str):
    """A command column: one value per entry of ``times`` (none given: its default at each)."""
    accepted = f"one number per time, each >= {lo:g} and <= {hi:g}"
    doc = f"{doc} (default {COMMAND_DEFAULTS[key]:g} at every time)"
    return declared((), lo, hi, unit, doc, parse=_numbers, accepted=accepted)


def _numbers(table, key, where, spec) -> tuple[float, ...]:
    return tuple(float(v) for v in read_number_list(table, key, where, None, spec.lo, spec.hi))


@dataclasses.dataclass(frozen=True)
class CommandsTable:
    """``[commands]``: held set-points from each time on (a config without it flies the
    paper's climb and attitude steps)."""

    times: tuple[float, ...] = declared(
        (),
        0.0,
        3600.0,
        "s",
        "required: when each set-point starts",
        parse=_times,
        accepted="1 to 10000 times from 0, strictly increasing, within the flight",
    )
    altitude: tuple[float, ...] = _column("altitude", 0.0, ALTITUDE_MAX, "m", "altitude")
    roll_deg: tuple[float, ...] = _column("roll_deg", -45.0, 45.0, "deg", "roll")
    pitch_deg: tuple[float, ...] = _column("pitch_deg", -45.0, 45.0, "deg", "pitch")
    yaw_deg: tuple[float, ...] = _column("yaw_deg", -360.0, 360.0, "deg", "heading")

    def columns(self) -> np.ndarray:
        """(len(times), 4): altitude [m] and roll, pitch, yaw [rad]; a column not given holds
        its default at every time."""
        k = len(self.times)
        out = []
        for key, default in COMMAND_DEFAULTS.items():
            value = getattr(self, key) or (default,) * k
            if len(value) != k:
                raise ConfigError(
                    f"commands.{key}: expected a list of {k} numbers (one per time), "
                    f"got {len(value)}"
                )
            out.append(np.radians(value) if key.endswith("_deg") else np.asarray(value))
        return np.stack(out, axis=1)


def _windows(table, key, where, spec) -> tuple[float, ...]:
    edges = read_number_list(table, key, where, None, spec.lo, spec.hi, 2, 64)
    if np.any(np.diff(edges) <= 0):
        raise ConfigError(f"{where}{key}: need at least two strictly increasing times")
    return tuple(float(e) for e in edges)


def _realisation(table, key, where, spec) -> int:
    return read_integer(table, key, where, None, 0, SEED_MAX)


@dataclasses.dataclass(frozen=True)
class FlightSettings:
    """The top level of a simulate config (its tables are read apart)."""

    duration: float = declared(50.0, 0.0, 3600.0, "s", "the flight", lo_open=True)
    dt: float = declared(0.01, 1e-4, 0.05, "s", "time step; duration is whole steps of it")
    controller: str = declared(
        "tdc",
        doc="its gains: [tdc] (also indi), [pid] or [px4]",
        parse=parse_spec,
        accepted=SPEC_ACCEPTED,
    )
    integrator: Integrator = declared("rk4", choices=INTEGRATORS)
    seed: int = declared(0, 0, SEED_MAX, doc="noise keys (turbulence, sensors)")
    decimation: int = declared(1, 1, SEED_MAX, doc="steps per stored sample (<= the flight's)")
    windows: tuple[float, ...] = declared(
        (),
        0.0,
        3600.0,
        "s",
        "edges of the metric windows (default: from the faults)",
        parse=_windows,
        accepted="2 to 64 increasing times within the flight",
    )
    realisation: int | None = declared(
        None,
        doc="noise key fold_in(seed, this): one member of an ensemble, replayed",
        parse=_realisation,
        accepted=f"integer from 0 to {SEED_MAX}",
    )
