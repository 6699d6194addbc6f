"""The variants of a batch tuning job (``hexajax tune --batch FILE``): one vehicle per row.

A CSV file (header row, one variant per row) or a TOML file of ``[[variant]]`` tables. Each row
names any field of a ``[vehicle]`` table (``mass``, ``arm_length``, ``layout``, rotor constants,
``inertia = [xx, yy, zz]`` or the columns ``inertia_xx``, ``inertia_yy``, ``inertia_zz``, ...)
and optionally ``name`` and ``thrust_to_weight`` (sets ``rotor_speed_max``: n b Ω_max² = T/W ·
m g). Fields a row leaves out (or an empty CSV cell) keep the config's vehicle. Every row is
validated as a ``[vehicle]`` table; all rows must have the same number of rotors (one compiled
optimisation holds them all).

    name,mass,arm_length
    light,1.3,0.2
    heavy,1.9,0.25
"""

from __future__ import annotations

import io
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd

from hexajax.config import VEHICLE_KEYS, read_vehicle
from hexajax.errors import ConfigError
from hexajax.schema import show
from hexajax.userfiles import load_toml, read_text
from hexajax.vehicle import VehicleParams

WHAT = "--batch"
MAX_VARIANTS = 256  # one vmapped optimiser run holds every variant's ensembles
INERTIA_COLUMNS = ("inertia_xx", "inertia_yy", "inertia_zz")
EXTRA = {"name", "thrust_to_weight", *INERTIA_COLUMNS}
NAME = re.compile(r"^[A-Za-z0-9_.+-]{1,64}$")


def read(path, base_vehicle: dict | None = None) -> tuple[pd.DataFrame, list[VehicleParams]]:
    """(one row per variant as given, with ``name``; the variants' vehicles)."""
    rows = _rows(path)
    if not rows:
        raise ConfigError(f"{WHAT}: {path} has no variants")
    if len(rows) > MAX_VARIANTS:
        raise ConfigError(f"{WHAT}: {path} has {len(rows)} variants; at most {MAX_VARIANTS}")
    vehicles, names = [], []
    for i, row in enumerate(rows):
        where = f"{WHAT}: {path} row {i + 1}"
        unknown = sorted(set(row) - VEHICLE_KEYS - EXTRA)
        if unknown:
            raise ConfigError(f"{where}: unknown field {show(unknown[0])}; allowed: name, "
                              f"thrust_to_weight, {', '.join(sorted(VEHICLE_KEYS))}, "
                              f"{', '.join(INERTIA_COLUMNS)}")  # fmt: skip
        name = row.get("name", f"row{i + 1}")
        if not isinstance(name, str) or not NAME.match(name):
            raise ConfigError(f"{where}: name must be 1-64 letters, digits or _.+-, got "
                              f"{show(name)}")  # fmt: skip
        names.append(name)
        vehicles.append(_vehicle(row, base_vehicle or {}, where))
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ConfigError(f"{WHAT}: {path}: variant names repeated: {', '.join(dup[:5])}")
    counts = sorted({v.n_rotors for v in vehicles})
    if len(counts) > 1:
        raise ConfigError(f"{WHAT}: {path}: variants with {counts} rotors; one batch tunes one "
                          "rotor count (split the file)")  # fmt: skip
    frame = pd.DataFrame([{"name": n} | {k: v for k, v in r.items() if k != "name"}
                          for n, r in zip(names, rows)])  # fmt: skip
    return frame, vehicles


def _rows(path) -> list[dict]:
    if Path(path).suffix.lower() == ".toml":
        data = load_toml(path, WHAT)
        unknown = sorted(set(data) - {"variant"})
        if unknown or not isinstance(data.get("variant"), list):
            raise ConfigError(f"{WHAT}: {path} must hold [[variant]] tables (one per variant)"
                              + (f", not {show(unknown[0])}" if unknown else ""))  # fmt: skip
        if not all(isinstance(r, dict) for r in data["variant"]):
            raise ConfigError(f"{WHAT}: {path}: each variant must be a table")
        return [dict(r) for r in data["variant"]]
    text = read_text(path, WHAT)
    try:
        frame = pd.read_csv(io.StringIO(text), dtype=object, keep_default_na=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, ValueError) as e:
        detail = " ".join(str(e).split())
        raise ConfigError(f"{WHAT}: {path} is not a CSV table ({detail})") from None
    return [{k: _cell(v) for k, v in r.items() if str(v).strip() != ""}
            for r in frame.to_dict("records")]  # fmt: skip


def _cell(text: str):
    """A CSV cell: a number where it parses as one, else the text."""
    text = str(text).strip()
    try:
        return int(text) if re.fullmatch(r"[+-]?\d{1,18}", text) else float(text)
    except ValueError:
        return text


def _vehicle(row: dict, base: dict, where: str) -> VehicleParams:
    table = dict(base)
    table |= {k: v for k, v in row.items() if k in VEHICLE_KEYS}
    if any(c in row for c in INERTIA_COLUMNS):
        if "inertia" in row:
            raise ConfigError(f"{where}: give inertia or inertia_xx/yy/zz, not both")
        default = np.asarray(read_vehicle({"vehicle": dict(base)}).inertia, dtype=float)
        table["inertia"] = [row.get(c, float(default[i])) for i, c in enumerate(INERTIA_COLUMNS)]
    try:
        vehicle = read_vehicle({"vehicle": table})
        if "thrust_to_weight" in row:
            if "rotor_speed_max" in row:
                raise ConfigError("vehicle.thrust_to_weight: give it or rotor_speed_max, not both")
            ratio = row["thrust_to_weight"]
            if isinstance(ratio, bool) or not isinstance(ratio, (int, float)) or not (
                    1.05 <= ratio <= 20.0):  # fmt: skip
                raise ConfigError(f"vehicle.thrust_to_weight: must be a number from 1.05 to 20, "
                                  f"got {show(ratio)}")  # fmt: skip
            weight = float(vehicle.mass) * float(vehicle.gravity)
            table["rotor_speed_max"] = math.sqrt(
                ratio * weight / (vehicle.n_rotors * float(vehicle.thrust_coeff))
            )
            vehicle = read_vehicle({"vehicle": table})
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None
    return vehicle
