"""``gains.json``: TDC gains with units, as written by ``hexajax tune`` and read by ``--gains``.

    {"controller": "tdc",
     "tuned": {"omega_n": {"roll": 3.1, "pitch": 2.4, "unit": "rad/s"}, ...},
     "start": {...}, ...}

Reading takes the ``tuned`` table; gains it does not name keep the base (paper) values.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from hexajax.config import ConfigError
from hexajax.control import TDCGains

GAIN_UNITS = {"omega_n": "rad/s", "zeta": "-", "b_hat_inv": "kg m^2", "tau": "rad/s"}
AXES = ("roll", "pitch")


def gains_table(gains: TDCGains) -> dict:
    """{name: {"roll": x, "pitch": y, "unit": u}} of the roll/pitch TDC gains."""
    out = {}
    for name, unit in GAIN_UNITS.items():
        values = np.asarray(getattr(gains, name), dtype=float)
        out[name] = {axis: float(v) for axis, v in zip(AXES, values)} | {"unit": unit}
    return out


def read(path, base: TDCGains) -> TDCGains:
    """TDC gains of a gains.json (one-line ConfigError on any problem)."""
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ConfigError(f"--gains: file not found: {path}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"--gains: {path} is not valid JSON ({e})") from None
    if not isinstance(data, dict) or data.get("controller", "tdc") != "tdc":
        raise ConfigError(f"--gains: {path} does not hold TDC gains (controller must be 'tdc')")
    table = data.get("tuned")
    if not isinstance(table, dict):
        raise ConfigError(f"--gains: {path} has no 'tuned' table")
    values = {}
    for name, entry in table.items():
        if name not in GAIN_UNITS:
            raise ConfigError(f"--gains: unknown gain {name!r}; allowed: {', '.join(GAIN_UNITS)}")
        try:
            pair = [float(entry[a]) for a in AXES]
        except (KeyError, TypeError, ValueError):
            raise ConfigError(f"--gains: {name} needs numeric 'roll' and 'pitch'") from None
        if not all(math.isfinite(v) and v > 0 for v in pair):
            raise ConfigError(f"--gains: {name} must be positive and finite, got {pair}")
        values[name] = np.array(pair)
    return dataclasses.replace(base, **values)
