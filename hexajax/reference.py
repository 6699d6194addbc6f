"""Every config key of every command, with its default, accepted values and unit, walked from
the declarations themselves: ``python -m hexajax.reference > docs/config_reference.md``.

Nothing here restates a range or runs a reader. Each table is a dataclass whose fields are
declared with ``hexajax.fields.declared`` (default, range, unit, meaning; a ``parse`` with its
accepted values in words where no range says them), read by ``hexajax.schema.read``; the gains
are declared with ``hexajax.tunable.gain``. What is not one field (a table, a list of gain
names, the controller spec's grammar) is said once, in NOTES. tests/test_examples.py checks that
the committed docs/config_reference.md is this module's output.
"""

from __future__ import annotations

import dataclasses
import math
import sys

# What is not one declared field: said once, here.
NOTES = {
    "px4": "table: `params` (a PX4 .params file or airframe script) or `airframe` "
    "(typhoon_h480), then PX4 parameters by name, e.g. MC_ROLLRATE_P = 0.1 "
    "([docs/px4.md](px4.md))",
    "preset": "firefly (the default vehicle) | typhoon_h480 (PX4 SITL's, docs/px4.md)",
    "controllers": "list of controller specs; KIND:PATH flies the gains.json at PATH",
    "free": "list of declared gain names (`hexajax tune --list-gains`)",
    "drag": "true | false (false: no rotor H-force, rolling moment or airframe drag)",
    "layout": "PNPNPN | PPNNPN",
    "arm_angles_deg": "4 to 12 arm angles in [-360, 360] deg, with spin_signs",
    "spin_signs": "+1 or -1 per rotor (with arm_angles_deg)",
    "envelope": "a table (below) or false",
    "sensors": "a preset name (ideal | typical | harsh) or a table `[sensors]` (below)",
    "start": "table of starting gains by name (see Gains)",
    "vehicle": "table (see [vehicle])",
    "inputs": "written by hexajax into a run's config.json: {file: SHA-256} of every file the "
    "config reads (`[px4] params`, a sweep's gains files); a resume refuses a file "
    "that changed since",
}


def _bound(lo, hi, lo_open=False) -> str:
    parts = []
    if lo is not None and math.isfinite(lo):
        parts.append(f"{'>' if lo_open else '>='} {lo:g}")
    if hi is not None and math.isfinite(hi):
        parts.append(f"<= {hi:g}")
    return " and ".join(parts) or "any number"


def _fmt(value) -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):  # as TOML spells it
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    return repr(value) if isinstance(value, str) else str(value)


def _gain(rng, default) -> tuple[str, str, str]:
    """(default, accepted values, unit and tuning range) of a declared gain."""
    scale = " × the model's inertia" if rng.per_inertia else ""
    tuning = f"tuned in [{rng.lo:g}, {rng.hi:g}]{scale}"
    return _fmt(default), rng.allowed, f"{rng.unit}; {tuning}"


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|")


def _table(title: str, rows: dict) -> list[str]:
    """A markdown table of {key: (default, accepted, unit / meaning)}, by key."""
    head = [
        f"### {title}",
        "",
        "| key | default | accepted | unit / meaning |",
        "|---|---|---|---|",
    ]
    body = [
        "| " + " | ".join(_cell(c) for c in (f"`{key}`", *rows[key])) + " |" for key in sorted(rows)
    ]
    return head + body + [""]


def _vehicle_declared() -> dict:
    from hexajax.vehicle import VehicleParams

    return declared_rows(VehicleParams, VehicleParams.default()) | {
        key: ("—", NOTES[key], "")
        for key in ("layout", "preset", "drag", "arm_angles_deg", "spin_signs")
    }


def _gains_declared(gains, strip_outer: bool) -> dict:
    from hexajax import tunable

    out = {}
    for path, rng in tunable.declared(gains).items():
        key = path.removeprefix("outer.") if strip_outer else path
        value = tunable.get(gains, path)
        default = [float(x) for x in value] if getattr(value, "ndim", 0) else float(value)
        out[key] = _gain(rng, default)
    return out


def _sensors_declared() -> dict:
    from hexajax.fields import specs
    from hexajax.modes import GYRO_FILTERS
    from hexajax.sensors import PRESET_NAMES, Sensors
    from hexajax.tunable import declared

    gains, fields = declared(Sensors()), declared_rows(Sensors)
    out = {
        k: ("preset's", gains[k].allowed, gains[k].unit)
        if k in gains
        else ("preset's", *fields[k][1:])
        for k in specs(Sensors)
    }
    out["truth"] = ("preset's", "0 or 1", fields["truth"][2])  # read_sensors refuses between
    out["preset"] = ("'ideal'", " | ".join(PRESET_NAMES), "the suite the overrides start from")
    out["gyro_filter"] = ("preset's", " | ".join(GYRO_FILTERS), "the gyro low-pass's form")
    return out


def _declared_table(title, cls, preset=None, extra=None) -> list[str]:
    """The table of a declared dataclass (and of ``extra``, read into the same table)."""
    rows = declared_rows(cls, preset) | (declared_rows(extra) if extra else {})
    return _table(title, rows)


def _simulate(lines):
    from hexajax.config import TABLES, _table_keys
    from hexajax.control import PIDGains, TDCGains
    from hexajax.control.tdc import DELAYED_INPUTS
    from hexajax.flight_tables import (
        CommandsTable,
        FaultEntry,
        FlightSettings,
        FlownTable,
        InitialTable,
        WindTable,
    )
    from hexajax.vehicle import VehicleParams

    v = VehicleParams.default()
    top = declared_rows(FlightSettings) | {
        key: ("—", NOTES.get(key, f"table `[{key}]` (below)"), "") for key in TABLES | {"flown"}
    }
    top["faults"] = ("the paper's", "`[[faults]]` tables (below)", "")
    tdc = _gains_declared(TDCGains.paper(v), True)
    tdc = {k: tdc[k] for k in _table_keys(TDCGains.paper(v))} | {
        "accel_filter": ("false", "true | false", "indi: true"),
        "delayed_input": ("'command'", " | ".join(DELAYED_INPUTS), "indi: actuator_model"),
    }
    pid = _gains_declared(PIDGains.paper(v), True)
    pid = {k: pid[k] for k in _table_keys(PIDGains.paper(v))}
    lines += [
        "## `hexajax simulate --config FILE` (and `reproduce`, `acai`: `[vehicle]` only)",
        "",
        "Example: [`examples/paper.toml`](../examples/paper.toml).",
        "",
    ]
    lines += _table("top level", top)
    lines += ["`[vehicle]`: see [its section](#vehicle) below.", ""]
    lines += _table("[tdc] (also indi)", tdc)
    lines += _table("[pid]", pid)
    lines += _declared_table("[commands] (without it: the paper's flight)", CommandsTable)
    lines += _declared_table("[[faults]] (each entry)", FaultEntry)
    lines += _declared_table("[initial]", InitialTable)
    lines += _declared_table("[flown]", FlownTable)
    lines += _declared_table("[wind] (without it: the paper's wind)", WindTable)
    sensors = _sensors_declared()
    lines += _table('[sensors] (or `sensors = "typical"`)', sensors)


def _tune(lines):
    from tuning.config import (
        PRESETS,
        TABLES,
        CmaesTable,
        ObjectiveTable,
        OptimizerSettings,
        TuneSettings,
    )
    from tuning.detector import DetectorSearch
    from tuning.ensemble import SPLITS, Flight, SplitSpec
    from tuning.envelope import Draws, Envelope
    from tuning.minmax import Alternation
    from tuning.objective import CostWeights

    quick = PRESETS["quick"]
    top = declared_rows(TuneSettings) | {
        key: ("—", NOTES.get(key, f"table `[{key}]` (below)"), "")
        for key in TABLES | {"objective", "adversarial", "detector", "free", "envelope", "inputs"}
    }
    top["preset"] = ("'quick'", " | ".join(PRESETS), "the defaults below are quick's")
    lines += [
        "## `hexajax tune --config FILE`",
        "",
        "Example, every key explained: [`examples/tune.toml`](../examples/tune.toml). "
        "A preset (`quick`, `paper`, `full`) sets the defaults; the file overrides them. "
        "Defaults below are the `quick` preset's.",
        "",
    ]
    lines += _table("top level", top)
    lines += ["`[start]`: any gain of [Gains](#gains) by name. `[vehicle]`: [below](#vehicle).", ""]
    lines += _declared_table("[flight]", Flight, quick.flight)
    for s in SPLITS:
        title = f"[{s}] (Cartesian splits, `envelope = false`; the quick preset's)"
        lines += _declared_table(title, SplitSpec, getattr(quick, s))
    for title, cls in (
        ("[weights]", CostWeights),
        ("[objective] (an envelope tune's risk: cvar)", ObjectiveTable),
        ("[optimizer]", OptimizerSettings),
        ("[cmaes]", CmaesTable),
        ("[adversarial]", Alternation),
        ("[detector] (+fdi specs: tuning/detector.py)", DetectorSearch),
    ):
        table = title.split()[0].strip("[]")
        lines += _declared_table(title, cls, getattr(quick, table, None))
    lines += _declared_table(
        "[envelope] (also `hexajax certify --envelope FILE`)", Envelope, extra=Draws
    )


def _sweep(lines):
    from hexajax.sweep.config import PRESETS, Axes, SweepSettings

    quick = PRESETS["quick"]
    top = declared_rows(SweepSettings, SweepSettings(duration=quick.duration)) | {
        "preset": ("'quick'", " | ".join(PRESETS), "the defaults below are quick's"),
        "controllers": (_fmt(quick.controllers), NOTES["controllers"], ""),
        "inputs": ("—", NOTES["inputs"], ""),
        "vehicle": ("—", NOTES["vehicle"], ""),
        "axes": ("—", "table `[axes]` (below)", ""),
    }
    lines += [
        "## `hexajax sweep --config FILE`",
        "",
        "Example: [`examples/sweep.toml`](../examples/sweep.toml). Each `[axes]` key is a "
        "list of values (`seeds`: a count); the sweep flies their product.",
        "",
    ]
    lines += _table("top level", top)
    lines += _declared_table("[axes]", Axes, quick.axes)


def _batch_and_vehicle(lines):
    from hexajax.config import VEHICLE_KEYS
    from hexajax.vehicle import VehicleParams
    from tuning.variants import EXTRA, INERTIA_COLUMNS, MAX_VARIANTS, NAME, THRUST_TO_WEIGHT

    vehicle = _vehicle_declared()
    inertia = next(f for f in dataclasses.fields(VehicleParams) if f.name == "inertia")
    spec = inertia.metadata["schema"]
    extra = {
        "name": ("row number", f"matches `{NAME.pattern}`", "the variant's name"),
        "thrust_to_weight": (
            "—",
            "a number from {:g} to {:g}".format(*THRUST_TO_WEIGHT),
            "sets rotor_speed_max for this thrust-to-weight ratio",
        ),
    }
    extra |= {
        c: ("—", _bound(spec.lo, spec.hi), "kg m² (one entry of `inertia`)")
        for c in INERTIA_COLUMNS
    }
    assert set(extra) == set(EXTRA), "a --batch column without a description"
    lines += [
        "## `hexajax tune --batch FILE` columns",
        "",
        f"A CSV (or TOML `[[variant]]` tables) of at most {MAX_VARIANTS} rows; example "
        "[`examples/variants.csv`](../examples/variants.csv). Columns: any `[vehicle]` key "
        "(below) and these, which exist only here:",
        "",
    ]
    lines += _table("--batch only", extra)
    lines += [
        '<a id="vehicle"></a>',
        "",
        "## `[vehicle]` (every command)",
        "",
        "Defaults: the AscTec Firefly-class hexacopter of docs/physics.md; optional rotor "
        "terms (docs/physics.md §3) are off at their defaults.",
        "",
    ]
    assert set(vehicle) == VEHICLE_KEYS, "a [vehicle] key without a row"
    lines += _table("[vehicle]", vehicle)


def _gains(lines):
    from hexajax.control import PIDGains, TDCGains
    from hexajax.sensors import Sensors
    from hexajax.vehicle import VehicleParams

    v = VehicleParams.default()
    declared = (
        _gains_declared(TDCGains.paper(v), False)
        | {
            f"pid.{k}": g
            for k, g in _gains_declared(PIDGains.paper(v), False).items()
            if not k.startswith("outer.")
        }
        | {f"sensors.{k}": g for k, g in _gains_declared(Sensors(), False).items()}
    )
    declared = {
        (k if k.startswith(("outer.", "pid.", "sensors.")) else f"tdc.{k}"): g
        for k, g in declared.items()
    }
    lines += [
        '<a id="gains"></a>',
        "",
        "## Gains",
        "",
        "Every declared gain (hexajax/tunable.py): the values any reader accepts (a "
        "config's `[tdc]`/`[pid]` table, a gains file, a tune's `[start]`) and the range "
        "`hexajax tune` searches. `free` names them dotted; `[tdc]`/`[pid]` tables take "
        "the controller's and the `outer.` gains without their prefix.",
        "",
    ]
    lines += _table("declared gains", declared)


def declared_rows(cls, base=None) -> dict:
    """{key: (default, accepted, unit / meaning)} of a table declared with
    ``fields.declared`` (issue 30's form: walked, not probed); ``base``: the instance whose
    values are shown as the defaults (a preset's), default ``cls()``."""
    from hexajax.fields import specs
    from hexajax.schema import toml_value

    base = cls() if base is None else base
    out = {}
    for name, spec in specs(cls).items():
        default = toml_value(getattr(base, name), spec)
        if spec.accepted:
            accepted = spec.accepted
        elif spec.length:
            accepted = f"{spec.length} numbers, each {_bound(spec.lo, spec.hi, spec.lo_open)}"
        elif spec.choices and isinstance(default, str):
            accepted = " | ".join(spec.choices)
        elif spec.choices:
            accepted = "list of: " + " | ".join(spec.choices)
        elif spec.integer or (isinstance(default, int) and not isinstance(default, bool)):
            accepted = f"integer from {int(spec.lo)} to {int(spec.hi)}"
        elif isinstance(default, bool):
            accepted = "true | false"
        else:
            accepted = _bound(spec.lo, spec.hi, spec.lo_open)
        meaning = "; ".join(part for part in (spec.unit, spec.doc) if part)
        out[name] = (
            "—" if default == [] else _fmt(default),
            accepted,
            meaning,
        )
    return out


def _identify(lines):
    from hexajax.identify.run import Options

    declared = declared_rows(Options)
    lines += [
        "## `hexajax identify LOG… --config FILE`",
        "",
        "`[vehicle]` (below; `mass` required) is the prior, and `[identify]`:",
        "",
    ]
    lines += _table("[identify]", declared)


def _certify(lines):
    from tuning.certify_options import Options

    declared = declared_rows(Options)
    lines += [
        "## `hexajax certify --config FILE`",
        "",
        "`[vehicle]` (below) and `[certify]`; each key is also an option of the same name "
        "(`--pass-rate` for `pass_rate`), which wins over the file:",
        "",
    ]
    lines += _table("[certify]", declared)


def render() -> str:
    lines = [
        "# Config key reference",
        "",
        "Generated by `python -m hexajax.reference > docs/config_reference.md` from the "
        "declarations every reader reads by (hexajax/reference.py); do not edit by hand. "
        "Every key is optional unless it says required; — means no single default (the "
        "preset, the paper's flight or a table of its own gives it). A bad value is one "
        "line naming the key, exit status 2. A bound that depends on the flight (an onset "
        "within its duration, a motor number within the rotor count) is checked against "
        "it and said in words. A file that a config names (`[px4] params`, a sweep's `KIND:PATH` "
        "gains) is read relative to that config's own directory, whatever the working "
        "directory (an absolute path is used as it is); a resumable run records each "
        "such file's SHA-256 (`inputs`) and refuses to resume once one has changed.",
        "",
    ]
    for part in (_simulate, _tune, _sweep, _certify, _identify, _batch_and_vehicle, _gains):
        part(lines)
    return "\n".join(lines).rstrip() + "\n"


if __name__ == "__main__":
    sys.stdout.write(render())
