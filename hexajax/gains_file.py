"""``gains.json``: TDC gains with units, as written by ``hexajax tune`` and read by ``--gains``.

    {"controller": "tdc",
     "tuned": {"omega_n": {"roll": 3.1, "pitch": 2.4, "unit": "rad/s"}, ...},
     "start": {...}, ...}

Reading takes the ``tuned`` table; gains it does not name keep the base (paper) values.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np

from hexajax.control import TDCGains
from hexajax.errors import ConfigError
from hexajax.schema import show
from hexajax.userfiles import load_json

GAIN_UNITS = {"omega_n": "rad/s", "zeta": "-", "b_hat_inv": "kg m^2", "tau": "rad/s"}
AXES = ("roll", "pitch")


def gains_table(gains: TDCGains) -> dict:
    """{name: {"roll": x, "pitch": y, "unit": u}} of the roll/pitch TDC gains."""
    out = {}
    for name, unit in GAIN_UNITS.items():
        values = np.asarray(getattr(gains, name), dtype=float)
        out[name] = {axis: float(v) for axis, v in zip(AXES, values)} | {"unit": unit}
    return out


class OtherVehicleWarning(UserWarning):
    """Gains tuned for one vehicle flown on another."""


def read(path, base: TDCGains, what: str = "--gains", vehicle=None) -> TDCGains:
    """TDC gains of a gains.json (one-line ConfigError naming ``what`` on any problem). With
    ``vehicle``: warns (OtherVehicleWarning) if the file was tuned for a different one."""
    data = load_json(path, what)
    if vehicle is not None and isinstance(data.get("vehicle"), dict):
        from hexajax.config import vehicle_differences, vehicle_table

        differ = vehicle_differences(data["vehicle"], vehicle_table(vehicle))
        if differ:
            warnings.warn(f"{what}: {path} was tuned for another vehicle (it differs in "
                          f"{', '.join(differ[:4])}); flying its gains on this one",
                          OtherVehicleWarning, stacklevel=2)  # fmt: skip
    if data.get("controller", "tdc") != "tdc":
        raise ConfigError(f"{what}: {path} does not hold TDC gains (controller must be 'tdc')")
    table = data.get("tuned")
    if not isinstance(table, dict):
        raise ConfigError(f"{what}: {path} has no 'tuned' table")
    values = {}
    for name, entry in table.items():
        if name not in GAIN_UNITS:
            raise ConfigError(f"{what}: unknown gain {show(name)}; allowed: "
                              f"{', '.join(GAIN_UNITS)}")  # fmt: skip
        values[name] = _pair(entry, name, what)
    return dataclasses.replace(base, **values)


def _pair(entry, name: str, what: str) -> np.ndarray:
    """[roll, pitch] of one gain entry: exactly those axes (plus its unit), each a positive,
    finite JSON number — not a string, not true/false."""
    unit = GAIN_UNITS[name]
    if not isinstance(entry, dict):
        raise ConfigError(f"{what}: {name} must be a table with 'roll' and 'pitch', "
                          f"got {show(entry)}")  # fmt: skip
    unknown = set(entry) - {*AXES, "unit"}
    if unknown:
        raise ConfigError(f"{what}: {name} has unknown axis {show(sorted(unknown)[0])}; "
                          f"allowed: {', '.join(AXES)} (and 'unit')")  # fmt: skip
    if entry.get("unit", unit) != unit:
        raise ConfigError(f"{what}: {name} must be in {unit!r}, got unit {show(entry['unit'])}")
    pair = []
    for axis in AXES:
        v = entry.get(axis)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ConfigError(f"{what}: {name}.{axis} must be a number, got {show(v)}")
        try:
            v = float(v)
        except OverflowError:
            v = math.inf
        from hexajax.config import TDC_GAIN_BOUNDS

        lo, hi = TDC_GAIN_BOUNDS[name]
        if not (math.isfinite(v) and lo <= v <= hi):
            raise ConfigError(f"{what}: {name}.{axis} must be positive and finite, >= {lo} and "
                              f"<= {hi}, got {show(entry.get(axis))}")  # fmt: skip
        pair.append(v)
    return np.array(pair)
