"""The variants of a batch tuning job (``hexajax tune --batch FILE``): one vehicle per row.

A CSV file (header row, one variant per row), a TOML file of ``[[variant]]`` tables or a JSON
list of objects (what a batch run keeps for ``--resume``: ``batch.json``). Each row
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

import csv
import io
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd

from hexajax.config import VEHICLE_KEYS, VEHICLE_SCALARS, read_vehicle
from hexajax.errors import ConfigError
from hexajax.schema import show
from hexajax.userfiles import load_json, load_toml, read_text
from hexajax.validity import THRUST_TO_WEIGHT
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
            raise ConfigError(
                f"{where}: unknown field {show(unknown[0])}; allowed: name, "
                f"thrust_to_weight, {', '.join(sorted(VEHICLE_KEYS))}, "
                f"{', '.join(INERTIA_COLUMNS)}"
            )
        name = row.get("name", f"row{i + 1}")
        if not isinstance(name, str) or not NAME.match(name):
            raise ConfigError(
                f"{where}: name must be 1-64 letters, digits or _.+-, got {show(name)}"
            )
        names.append(name)
        vehicles.append(_vehicle(row, base_vehicle or {}, where))
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ConfigError(f"{WHAT}: {path}: variant names repeated: {', '.join(dup[:5])}")
    counts = sorted({v.n_rotors for v in vehicles})
    if len(counts) > 1:
        raise ConfigError(
            f"{WHAT}: {path}: variants with {counts} rotors; one batch tunes one "
            "rotor count (split the file)"
        )
    frame = pd.DataFrame(
        [{"name": n} | {k: v for k, v in r.items() if k != "name"} for n, r in zip(names, rows)]
    )
    return frame, vehicles


def flown(frame: pd.DataFrame, vehicles) -> pd.DataFrame:
    """``frame`` with every blank number cell replaced by the vehicle's value (what it flew)."""
    frame = frame.copy()
    for col in frame.columns:
        if col in INERTIA_COLUMNS:
            value = [float(np.asarray(v.inertia)[INERTIA_COLUMNS.index(col)]) for v in vehicles]
        elif col == "thrust_to_weight":
            value = [float(v.thrust_to_weight()) for v in vehicles]
        elif col in VEHICLE_SCALARS:
            value = [float(getattr(v, col)) for v in vehicles]
        else:
            continue
        frame[col] = pd.to_numeric(frame[col], errors="coerce").fillna(pd.Series(value))
    return frame


def records(frame: pd.DataFrame) -> list[dict]:
    """The rows of ``read``'s frame as given (blank cells left out), for ``batch.json``."""

    def given(v):
        return not (isinstance(v, float) and math.isnan(v))

    return [
        {k: (v.item() if isinstance(v, np.generic) else v) for k, v in r.items() if given(v)}
        for r in frame.to_dict("records")
    ]


def _rows(path) -> list[dict]:
    suffix = Path(path).suffix.lower()
    if suffix == ".json":
        rows = load_json(path, WHAT, expect=list)
        if not all(isinstance(r, dict) for r in rows):
            raise ConfigError(f"{WHAT}: {path}: each variant must be an object")
        return [dict(r) for r in rows]
    if suffix == ".toml":
        data = load_toml(path, WHAT)
        unknown = sorted(set(data) - {"variant"})
        if unknown or not isinstance(data.get("variant"), list):
            raise ConfigError(
                f"{WHAT}: {path} must hold [[variant]] tables (one per variant)"
                + (f", not {show(unknown[0])}" if unknown else "")
            )
        if not all(isinstance(r, dict) for r in data["variant"]):
            raise ConfigError(f"{WHAT}: {path}: each variant must be a table")
        return [dict(r) for r in data["variant"]]
    lines = list(csv.reader(io.StringIO(read_text(path, WHAT)), skipinitialspace=True))
    lines = [line for line in lines if any(cell.strip() for cell in line)]
    if not lines:
        raise ConfigError(f"{WHAT}: {path} is empty (a header row and one row per variant)")
    header = [h.strip() for h in lines[0]]
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup or "" in header:
        raise ConfigError(
            f"{WHAT}: {path}: "
            + (f"column {show(dup[0])} appears twice" if dup else "a column has no name")
        )
    rows = []
    for i, line in enumerate(lines[1:], start=1):
        if len(line) != len(header):
            raise ConfigError(
                f"{WHAT}: {path} row {i}: {len(line)} cells for {len(header)} columns"
            )
        rows.append({h: _cell(h, c) for h, c in zip(header, line) if c.strip() != ""})
    return rows


NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?|[+-]?(inf|nan)", re.IGNORECASE)


def _cell(column: str, text: str):
    """A CSV cell: text for ``name`` and ``layout``, true/false for ``drag``, else a number
    where it is written as one (no ``1_5``), else the text (refused by the field's reader)."""
    text = text.strip()
    if column in ("name", "layout"):
        return text
    if column == "drag" and text.lower() in ("true", "false"):
        return text.lower() == "true"
    if NUMBER.fullmatch(text):
        value = float(text)
        return int(value) if re.fullmatch(r"[+-]?\d{1,15}", text) else value
    return text


GEOMETRY = ("layout", "arm_angles_deg", "spin_signs")


def _vehicle(row: dict, base: dict, where: str) -> VehicleParams:
    table = dict(base)
    if any(k in row for k in GEOMETRY):  # a row's geometry replaces the base's
        table = {k: v for k, v in table.items() if k not in GEOMETRY}
    table |= {k: v for k, v in row.items() if k in VEHICLE_KEYS}
    if any(c in row for c in INERTIA_COLUMNS):
        if "inertia" in row:
            raise ConfigError(f"{where}: give inertia or inertia_xx/yy/zz, not both")
        default = np.asarray(read_vehicle({"vehicle": dict(base)}).inertia, dtype=float)
        table["inertia"] = [row.get(c, float(default[i])) for i, c in enumerate(INERTIA_COLUMNS)]
    try:
        vehicle = read_vehicle({"vehicle": table}, derived="thrust_to_weight" not in row)
        if "thrust_to_weight" in row:
            if "rotor_speed_max" in row:
                raise ConfigError("vehicle.thrust_to_weight: give it or rotor_speed_max, not both")
            ratio = row["thrust_to_weight"]
            lo, hi = THRUST_TO_WEIGHT
            if (
                isinstance(ratio, bool)
                or not isinstance(ratio, (int, float))
                or not (lo <= ratio <= hi)
            ):
                raise ConfigError(
                    f"vehicle.thrust_to_weight: must be a number from {lo:g} to "
                    f"{hi:g}, got {show(ratio)}"
                )
            per_rotor = ratio * float(vehicle.mass) * float(vehicle.gravity) / vehicle.n_rotors
            b, k1 = float(vehicle.thrust_coeff), float(vehicle.thrust_coeff_linear)
            # Solve b Ω² + k₁ Ω = per_rotor for Ω (the thrust curve of docs/physics.md §2).
            table["rotor_speed_max"] = (math.sqrt(k1 * k1 + 4.0 * b * per_rotor) - k1) / (2.0 * b)
            vehicle = read_vehicle({"vehicle": table})
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None
    return vehicle
