"""``gains.json``: a controller's gains with units, as written by ``hexajax tune`` and read by
``--gains`` and a sweep's ``controllers = ["KIND:FILE"]``.

    {"controller": "tdc",                      # tdc | indi | pid (hexajax.control)
     "tuned": {"omega_n": {"roll": 3.1, "pitch": 2.4, "unit": "rad/s"},
               "outer.climb_kp": {"value": 4.0, "unit": "1/s"}, ...},
     "start": {...}, ...}

Names are the paths of the gains the controller declares (``hexajax.tunable``); [roll, pitch]
gains have ``roll`` and ``pitch``, scalar gains ``value``. Reading takes the ``tuned`` table;
gains it does not name keep the base (paper) values.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from hexajax import tunable
from hexajax.control import KINDS, make
from hexajax.errors import ConfigError
from hexajax.schema import read_gain, show
from hexajax.userfiles import load_json

AXES = ("roll", "pitch")


def form_of(controller) -> str:
    """tdc | indi | pid: the name a gains file and a table use for ``controller``."""
    return getattr(controller, "form", controller.kind)


def paper_controller(kind: str, vehicle=None):
    return make(kind, vehicle=vehicle)


def gains_table(gains) -> dict:
    """{path: {"roll": x, "pitch": y, "unit": u} or {"value": x, "unit": u}} of every declared
    gain of a gains pytree."""
    out = {}
    for path, rng in tunable.declared(gains).items():
        values = np.asarray(tunable.get(gains, path), dtype=float)
        entry = (
            {axis: float(v) for axis, v in zip(AXES, values)}
            if values.ndim
            else {"value": float(values)}
        )
        out[path] = entry | {"unit": rng.unit}
    return out


class OtherVehicleWarning(UserWarning):
    """Gains tuned for one vehicle flown on another."""


def read(path, base, what: str = "--gains", vehicle=None, dt: float | None = None):
    """``base`` (a controller) with the gains of a gains.json (one-line ConfigError naming
    ``what`` on any problem, including a file of another controller). The whole file is checked
    here, for every command that reads one: its gains, its sensor gains (``sensor_gains``;
    against the flight's ``dt`` where given) and, with ``vehicle``, a px4 file's rotor geometry
    against the vehicle (``hexajax.validity.check_geometry``); it warns (OtherVehicleWarning) if
    the file was tuned for a different vehicle."""
    data = load_json(path, what)
    _sensor_table(data, path, what, dt)
    kind = data.get("controller", "tdc")
    if kind not in KINDS:
        raise ConfigError(
            f"{what}: {path} names controller {show(kind)}; allowed: {', '.join(KINDS)}"
        )
    if kind != form_of(base):
        raise ConfigError(
            f"{what}: {path} holds {kind} gains; fly them as the {kind} "
            f"controller (this run flies {form_of(base)})"
        )
    table = data.get("tuned")
    if not isinstance(table, dict):
        raise ConfigError(f"{what}: {path} has no 'tuned' table")
    known = tunable.declared(base.gains)
    gains = base.gains
    given: dict[str, str] = {}  # gain path -> the key that named it
    for key, entry in table.items():
        name = _path(key, base)
        if name not in known:
            raise ConfigError(
                f"{what}: unknown gain {show(name)} for {kind}; allowed: {', '.join(known)}"
            )
        if name in given:  # two spellings of one gain: neither may silently win
            raise ConfigError(
                f"{what}: {path} names the gain {name} twice ({given[name]!r} and {key!r})"
            )
        given[name] = key
        width = int(np.size(tunable.get(base.gains, name)))
        value = _values(entry, name, known[name], width, f"{what}: {path}")
        gains = tunable.replace(gains, name, value if width > 1 else float(value[0]))
    # Only a file that is accepted warns: a refused one is one line, the error.
    if vehicle is not None and isinstance(data.get("vehicle"), dict):
        from hexajax.config import vehicle_differences, vehicle_table

        differ = vehicle_differences(data["vehicle"], vehicle_table(vehicle))
        if differ:
            warnings.warn(
                f"{what}: {path} was tuned for another vehicle (it differs in "
                f"{', '.join(differ[:4])}); flying its gains on this one",
                OtherVehicleWarning,
                stacklevel=2,
            )
    base = dataclasses.replace(base, gains=gains)
    if kind == "px4" and "px4" in data:  # the rotor geometry PX4's allocator was tuned with
        from hexajax.px4.params import with_airframe_table

        base = with_airframe_table(base, data["px4"], what, path)
    if vehicle is not None:  # a px4 file's geometry, and its filter cutoffs at the flight's dt
        from hexajax.validity import check_flight, check_geometry

        where = f"{what}: {path}: px4."
        if dt is None:
            check_geometry(base, vehicle, where)
        else:
            check_flight(vehicle, dt, controllers=[base], source=where)
    return base


def sensor_gains(path, what: str = "--gains", dt: float | None = None) -> dict:
    """{Sensors field: value} of a gains.json's tuned sensor gains (``sensors.tuned``, written
    by a tune with free ``sensors.*`` gains; {} if none), each within its declared range and,
    given the flight's ``dt``, a gyro cutoff the control rate can run."""
    return _sensor_table(load_json(path, what), path, what, dt)


def _sensor_table(data, path, what: str, dt) -> dict:
    from hexajax.sensors import Sensors
    from hexajax.validity import check_cutoff

    block = data.get("sensors") if isinstance(data, dict) else None
    if block is None:
        return {}
    table = block.get("tuned") if isinstance(block, dict) else None
    if not isinstance(table, dict):
        raise ConfigError(f"{what}: {path}: sensors must be a table with a 'tuned' table")
    known = tunable.declared(Sensors.preset("typical"))
    out = {}
    for key in table:
        if key not in known:
            raise ConfigError(
                f"{what}: {path}: unknown sensor gain {show(key)}; allowed: {', '.join(known)}"
            )
        out[key] = float(read_gain(table, key, f"{what}: {path}: sensors.tuned.", known[key], 1))
    if dt is not None and out.get("gyro_cutoff_hz"):  # 0: the filter is off
        check_cutoff(out["gyro_cutoff_hz"], dt, f"{what}: {path}: sensors.tuned.gyro_cutoff_hz")
    return out


def with_sensor_gains(scenario, gains: dict):
    """A (member-stacked) scenario whose sensors fly ``gains`` {field: value} (ideal members
    read the true state whatever the gains; no sensor model: unchanged)."""
    from hexajax.sensors import with_values

    return dataclasses.replace(scenario, sensors=with_values(scenario.sensors, gains))


def _path(name: str, base) -> str:
    """A gain's path in the controller's gains; a tuner's dotted name (``tdc.omega_n``,
    ``pid.angle_gain``; outer.* is a path already) is accepted too."""
    prefix = f"{base.kind}."
    return name[len(prefix) :] if isinstance(name, str) and name.startswith(prefix) else name


def _values(entry, name: str, rng: tunable.Range, width: int, what: str) -> np.ndarray:
    """[roll, pitch] (or [value]) of one gain entry: exactly those keys (plus its unit), each a
    finite JSON number within the gain's declared valid range — not a string, not true/false."""
    unit = rng.unit
    keys = AXES if width > 1 else ("value",)
    if not isinstance(entry, dict):
        raise ConfigError(
            f"{what}: {name} must be a table with {' and '.join(map(repr, keys))}, "
            f"got {show(entry)}"
        )
    unknown = set(entry) - {*keys, "unit"}
    if unknown:
        raise ConfigError(
            f"{what}: {name} has unknown axis {show(sorted(unknown)[0])}; "
            f"allowed: {', '.join(keys)} (and 'unit')"
        )
    if entry.get("unit", unit) != unit:
        raise ConfigError(f"{what}: {name} must be in {unit!r}, got unit {show(entry['unit'])}")
    if "value" in keys:
        entry = {**entry, name: entry.get("value")}  # one scalar: the message names the gain
        return np.array([read_gain(entry, name, f"{what}: ", rng, 1)])
    return np.array([read_gain(entry, k, f"{what}: {name}.", rng, 1) for k in keys])
