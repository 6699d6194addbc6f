"""PX4 parameter files both ways: QGroundControl's ``.params`` (tab-separated ``vehicle-id
component-id NAME value type`` rows, ``#`` comments) and an airframe script's ``param set`` /
``param set-default NAME value`` lines.

Reading keeps the parameters hexajax models (the gains of ``hexajax.px4.gains`` under their
PX4 names, ``CA_ROTOR_COUNT`` with ``CA_ROTOR{i}_PX/PY/KM`` and ``THR_MDL_FAC``) and skips the
rest of a full parameter dump; each value is checked against PX4's range. Writing emits exactly
those, each after a comment that says what it is, so a file written and read again gives the
same gains (``tests/test_px4.py``).
"""

from __future__ import annotations

import dataclasses
import math
import re
from typing import Any

import numpy as np

from hexajax import tunable
from hexajax.errors import ConfigError
from hexajax.px4.controller import PX4, Airframe
from hexajax.px4.gains import PX4Gains
from hexajax.userfiles import read_text
from hexajax.validity import CONDITION_MAX, condition_number

HEADER = "# Written by hexajax"  # marks a file hexajax may replace (--force)
FLOAT, INT32 = 9, 6  # MAV_PARAM_TYPE_REAL32, MAV_PARAM_TYPE_INT32
ROTOR_PARAM = re.compile(r"CA_ROTOR(\d+)_(PX|PY|KM)")


def gain_names() -> dict[str, str]:
    """{PX4 name: gain path} of every PX4 gain hexajax models."""
    return {path.upper(): path for path in tunable.declared(PX4Gains()) if "." not in path}


def _number(text: str, name: str, where: str) -> float:
    if "_" in text:  # Python's float() reads 6_5 as 65; PX4 and QGroundControl do not
        raise ConfigError(f"{where}: {name} = {text!r} is not a number")
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(f"{where}: {name} = {text!r} is not a number") from None
    if not math.isfinite(value):
        raise ConfigError(f"{where}: {name} = {text!r} is not finite")
    return value


AUTOPILOT = 1  # MAV_COMP_ID_AUTOPILOT1: the component whose parameters PX4's controllers read
TYPES = {INT32: "INT32", FLOAT: "REAL32"}  # the MAV_PARAM_TYPEs PX4's parameters have
INTEGER_PARAMS = ("CA_ROTOR_COUNT", "MC_AIRMODE", "CA_AIRFRAME")  # the INT32 ones read here


def _row_fields(fields, where):
    """(NAME, value text, type or None, component or None) of one line's fields; None for a
    shell line of an airframe script."""
    if fields[0] in ("then", "else") and len(fields) > 1:  # `then param set ...` on one line
        fields = fields[1:]
    if fields[0] == "param" and len(fields) >= 4 and fields[1] in ("set", "set-default"):
        return fields[2], fields[3], None, None
    if len(fields) == 5 and fields[0].isdigit() and fields[1].isdigit():
        ids = (int(fields[0]), int(fields[1]))
        if ids[1] == AUTOPILOT and (not fields[4].isdigit() or int(fields[4]) not in TYPES):
            raise ConfigError(
                f"{where}: type {fields[4]!r} of {fields[2]} is not a PX4 parameter "
                f"type (6: INT32, 9: REAL32)"
            )
        kind = int(fields[4]) if fields[4].isdigit() else None  # another component's: its own
        return fields[2], fields[3], kind, ids
    if fields[0] in (".", "set", "if", "fi", "then", "else") or "=" in fields[0]:
        return None  # shell lines of an airframe script
    raise ConfigError(
        f"{where}: expected 'VEHICLE COMPONENT NAME VALUE TYPE' (a QGroundControl "
        f".params row) or 'param set NAME VALUE', got {' '.join(fields)[:60]!r}"
    )


def parse(text: str, what: str, path) -> dict[str, float]:
    """{NAME: value} of a .params file or airframe script: every parameter it sets, by PX4's
    upper-case name, each with one value (a parameter set twice to different values, in two
    rows or both branches of a script's if/else, is refused naming both lines). A .params dump
    gives the autopilot's parameters (component 1) of one vehicle; rows of other components
    (a gimbal, a camera) are skipped."""
    rows: dict[str, tuple[float, int]] = {}
    vehicles, others = set(), set()
    kinds = []  # (name, value, type, where): checked once the rotors in use are known
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        where = f"{what}: {path} line {number}"
        row = _row_fields(line.split(), where)
        if row is None:
            continue
        name, text_value, kind, ids = row
        if ids is not None:
            vehicles.add(ids[0])
            if ids[1] != AUTOPILOT:
                others.add(ids[1])
                continue
        name = name.upper()
        value = _number(text_value, name, where)
        kinds.append((name, value, kind, where))
        if name in rows and rows[name][0] != value:
            raise ConfigError(
                f"{where}: {name} = {value!r}, but line {rows[name][1]} sets it to "
                f"{rows[name][0]!r}; a parameter must have one value"
            )
        rows.setdefault(name, (value, number))
    if len(vehicles) > 1:
        raise ConfigError(
            f"{what}: {path} holds the parameters of several vehicles (ids "
            f"{', '.join(map(str, sorted(vehicles)))}); give one "
            "vehicle's"
        )
    if not rows:
        extra = (
            f" (only components {', '.join(map(str, sorted(others)))}, not the autopilot's "
            f"{AUTOPILOT})"
            if others
            else ""
        )
        raise ConfigError(f"{what}: {path} sets no parameters{extra}")
    values = {name: value for name, (value, _) in rows.items()}
    used = rotors_in_use(values)
    for name, value, kind, where in kinds:
        slot = ROTOR_SLOT.fullmatch(name)
        if slot is None or int(slot.group(1)) < used:  # PX4 ignores unused slots, and so do we
            _check_type(name, value, kind, where)
    return values


ROTOR_SLOT = re.compile(r"CA_ROTOR(\d+)_\w+")


def _check_type(name: str, value: float, kind, where: str) -> None:
    """The type column of a row against the parameter's PX4 type, where hexajax reads it."""
    integer = name in INTEGER_PARAMS
    modelled = (
        integer or name in gain_names() or name == "THR_MDL_FAC" or ROTOR_PARAM.fullmatch(name)
    )
    if kind is not None and modelled and kind != (INT32 if integer else FLOAT):
        raise ConfigError(
            f"{where}: {name} has type {kind} ({TYPES[kind]}); PX4's {name} is "
            f"{'INT32 (6)' if integer else 'REAL32 (9)'}"
        )
    if integer and value != int(value):
        raise ConfigError(f"{where}: {name} = {value!r} is not an integer (PX4's {name} is INT32)")


def read(path, what: str = "--params") -> PX4:
    """The px4 controller of a parameter file: its gains (those it does not set keep PX4's
    defaults), its rotor geometry if it sets CA_ROTOR_COUNT (else the vehicle's) and
    THR_MDL_FAC."""
    return from_values(parse(read_text(path, what), what, path), what, path)[0]


def from_values(values: dict, what: str, path) -> tuple[PX4, dict]:
    """(controller, {NAME: value} of the parameters it took) of parsed parameters."""
    names = gain_names()
    declared = tunable.declared(PX4Gains())
    gains = PX4Gains()
    used = {}
    _check_modelled(values, what, path)
    for name, value in values.items():
        gain = names.get(name)
        if gain is None:
            continue
        value = _at_bound(value, declared[gain].valid)
        if not declared[gain].accepts(value):
            raise ConfigError(
                f"{what}: {path}: {name} must be {declared[gain].allowed} (PX4's "
                f"range), got {value!r}"
            )
        change: dict[str, Any] = {gain: value}
        gains = dataclasses.replace(gains, **change)
        used[name] = value
    fac = values.get("THR_MDL_FAC", 0.0)
    if not 0.0 <= fac <= 1.0:
        raise ConfigError(f"{what}: {path}: THR_MDL_FAC must be >= 0 and <= 1, got {fac!r}")
    if "THR_MDL_FAC" in values:
        used["THR_MDL_FAC"] = fac
    return PX4(gains, _airframe(values, used, what, path), thr_mdl_fac=fac), used


def _at_bound(value: float, bounds) -> float:
    """A bound for a value within float32 rounding of it: QGroundControl writes PX4's REAL32
    values in full (MC_PITCHRATE_P = 0.6 as 0.600000023841857910)."""
    for bound in bounds:
        if abs(value - bound) <= 2 * float(np.finfo(np.float32).eps) * max(1.0, abs(bound)):
            return float(bound)
    return value


# Parameters that would make PX4 fly another allocator than the one hexajax models, at the
# value hexajax models (a file that sets another value is refused, not silently flown).
MODELLED_AS = {"MC_AIRMODE": 0.0, "CA_AIRFRAME": 0.0}
ROTOR_AXIS = re.compile(r"CA_ROTOR(\d+)_(AX|AY|AZ)")
ROTOR_CT = re.compile(r"CA_ROTOR(\d+)_CT")


def rotors_in_use(values: dict) -> int:
    """The rotor slots PX4 reads: CA_ROTOR_COUNT's (without it, or while it is not yet checked
    to be a count, all 12 are taken as possibly in use)."""
    count = values.get("CA_ROTOR_COUNT", 12)
    return int(count) if _finite(count) and count == int(count) and 0 <= count <= 12 else 12


def _check_modelled(values: dict, what: str, path) -> None:
    """Refuse what would make PX4 fly another allocator than the one hexajax models. Rotor slots
    beyond CA_ROTOR_COUNT are ignored, as PX4 ignores them (a full dump carries all 12)."""
    for name, modelled in MODELLED_AS.items():
        if name in values and values[name] != modelled:
            raise ConfigError(
                f"{what}: {path}: {name} = {values[name]:g}; hexajax models "
                f"{name} = {modelled:g} only (docs/px4.md)"
            )
    used = rotors_in_use(values)
    for name, value in values.items():
        axis = ROTOR_AXIS.fullmatch(name)
        if axis and int(axis.group(1)) < used and value != (-1.0 if axis.group(2) == "AZ" else 0.0):
            raise ConfigError(
                f"{what}: {path}: {name} = {value:g}: tilted rotors are not "
                "modelled (thrust axis (0, 0, -1) only)"
            )
    cts = {v for n, v in values.items() if (m := ROTOR_CT.fullmatch(n)) and int(m.group(1)) < used}
    if len(cts) > 1:
        raise ConfigError(
            f"{what}: {path}: the CA_ROTOR{{i}}_CT differ ({sorted(cts)}); hexajax "
            "models equal thrust coefficients"
        )


def _airframe(values, used, what, path) -> Airframe | None:
    if "CA_ROTOR_COUNT" not in values:
        stray = sorted(n for n in values if ROTOR_PARAM.fullmatch(n))
        if stray:
            raise ConfigError(f"{what}: {path} sets {stray[0]} but not CA_ROTOR_COUNT")
        return None
    count = values["CA_ROTOR_COUNT"]
    if not _finite(count) or count != int(count) or not 4 <= count <= 12:
        raise ConfigError(
            f"{what}: {path}: CA_ROTOR_COUNT must be an integer from 4 to 12 "
            f"(a multirotor hexajax flies), got {count!r}"
        )
    count = int(count)
    used["CA_ROTOR_COUNT"] = count
    rotors: dict[str, list[float]] = {axis: [] for axis in ("PX", "PY", "KM")}
    for i in range(count):
        for axis in rotors:
            name = f"CA_ROTOR{i}_{axis}"
            if name not in values:
                raise ConfigError(
                    f"{what}: {path}: CA_ROTOR_COUNT is {count} but {name} is not "
                    "set (hexajax does not guess rotor geometry)"
                )
            lo, hi = ROTOR_RANGE[axis]
            if not lo <= values[name] <= hi:
                raise ConfigError(
                    f"{what}: {path}: {name} must be from {lo:g} to {hi:g} (PX4's "
                    f"range), got {values[name]!r}"
                )
            rotors[axis].append(values[name])
            used[name] = values[name]
    frame = Airframe(tuple(rotors["PX"]), tuple(rotors["PY"]), tuple(rotors["KM"]))
    check_allocatable(frame, f"{what}: {path}")
    return frame


ROTOR_RANGE = {"PX": (-100.0, 100.0), "PY": (-100.0, 100.0), "KM": (-1.0, 1.0)}  # PX4's [m], [m]


def check_allocatable(frame: Airframe, where: str) -> None:
    """Refuse a rotor geometry whose effectiveness cannot produce roll, pitch, yaw and the
    collective independently (every rotor at the centre, every KM 0, a line of rotors): PX4's
    pseudo-inverse of it is singular and its mix not finite."""
    e = np.asarray(frame.effectiveness(), dtype=float)
    number = condition_number(e)
    if not number <= CONDITION_MAX:
        axes = ("roll", "pitch", "yaw", "collective")
        weak = axes[int(np.argmin(np.linalg.norm(e, axis=1)))]
        cond = "infinite" if number == float("inf") else f"{number:.3g}"
        raise ConfigError(
            f"{where}: the CA_ROTOR* geometry cannot produce roll, pitch, yaw and "
            f"the collective independently (condition number {cond}, at most "
            f"{CONDITION_MAX:g}; weakest: {weak}); check "
            "CA_ROTOR{i}_PX/PY/KM"
        )


def _row(name, value, kind=FLOAT) -> str:
    # The shortest text that reads back as the same double: export → import is exact (PX4
    # stores REAL32, so the autopilot keeps the nearest float to it).
    text = str(int(value)) if kind == INT32 else repr(float(value))
    return f"1\t1\t{name}\t{text}\t{kind}"


def write_text(controller: PX4, airframe: Airframe, source: str = "") -> str:
    """The .params file of a px4 controller's gains, ``airframe`` (its own, or the vehicle's)
    and THR_MDL_FAC, in QGroundControl's format."""
    gains = controller.gains
    declared = tunable.declared(gains)
    lines = [
        HEADER + (f" from {source}" if source else ""),
        "# PX4 parameters hexajax models, for QGroundControl (Vehicle Setup > Parameters > "
        "Tools > Load from file).",
        "# hexajax's heave loop stands in for PX4's altitude control: its gains are not exported.",
        "#",
        "# Vehicle-Id Component-Id Name Value Type",
    ]
    for name, gain in gain_names().items():
        rng = declared[gain]
        lines.append(f"# {name}: {rng.why} [{rng.unit}]; accepted {rng.allowed}")
        lines.append(_row(name, float(np.asarray(getattr(gains, gain)))))
    lines.append("# CA_ROTOR_COUNT: number of rotors of the multirotor allocation")
    lines.append(_row("CA_ROTOR_COUNT", airframe.n_rotors, INT32))
    for i in range(airframe.n_rotors):
        lines.append(
            f"# CA_ROTOR{i}: motor {i + 1} position (PX forward, PY right) and "
            "moment ratio KM (> 0: counter-clockwise)"
        )
        lines += [
            _row(f"CA_ROTOR{i}_PX", airframe.px[i]),
            _row(f"CA_ROTOR{i}_PY", airframe.py[i]),
            _row(f"CA_ROTOR{i}_KM", airframe.km[i]),
        ]
    lines.append("# THR_MDL_FAC: thrust model factor (0: thrust linear in the motor signal)")
    lines.append(_row("THR_MDL_FAC", controller.thr_mdl_fac))
    return "\n".join(lines) + "\n"


def written_by_hexajax(path) -> bool:
    """The file starts with hexajax's header (a FIFO or device is never opened)."""
    try:
        return read_text(path, "--out").startswith(HEADER)
    except ConfigError:
        return False


def airframe_table(controller: PX4) -> dict:
    """{NAME: value} of a px4 controller's own geometry and THR_MDL_FAC, for gains.json."""
    out = {"THR_MDL_FAC": controller.thr_mdl_fac}
    frame = controller.airframe
    if frame is not None:
        out["CA_ROTOR_COUNT"] = frame.n_rotors
        for i in range(frame.n_rotors):
            out |= {
                f"CA_ROTOR{i}_PX": frame.px[i],
                f"CA_ROTOR{i}_PY": frame.py[i],
                f"CA_ROTOR{i}_KM": frame.km[i],
            }
    return out


def _finite(v) -> bool:
    try:
        return math.isfinite(v)
    except OverflowError:  # an integer beyond any float
        return False


def with_airframe_table(controller: PX4, table, what: str, path) -> PX4:
    """``controller`` with the geometry and THR_MDL_FAC of a gains.json's ``px4`` table."""
    if not isinstance(table, dict) or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and _finite(v)
        for v in table.values()
    ):
        raise ConfigError(f"{what}: {path}: px4 must be a table of finite parameter numbers")
    unknown = [
        k
        for k in table
        if k not in ("THR_MDL_FAC", "CA_ROTOR_COUNT") and not ROTOR_PARAM.fullmatch(k)
    ]
    if unknown:
        raise ConfigError(
            f"{what}: {path}: px4 has unknown parameter {unknown[0]!r}; allowed: "
            "CA_ROTOR_COUNT, CA_ROTOR{i}_PX/PY/KM, THR_MDL_FAC"
        )
    frame = from_values(dict(table), what, path)[0]
    return dataclasses.replace(controller, airframe=frame.airframe, thr_mdl_fac=frame.thr_mdl_fac)
