"""Every config key of every command, with its default, accepted values and unit, generated from
the readers themselves: ``python -m hexajax.reference > docs/config_reference.md``.

Nothing here restates a range. Each command's reader (hexajax.config, tuning.config,
hexajax.sweep.config, tuning.envelope) reads its example config while the schema's readers
(hexajax.schema) record what they were asked to accept: ``check_keys`` gives each table's keys,
``read_number``/``read_integer``/... their defaults and bounds. Keys a reader only reads when
present take their ranges from their declarations: the gains' ``valid`` ranges
(hexajax.tunable), the ``[vehicle]`` bounds (hexajax.config), the sensor limits
(hexajax.sensors.LIMITS) and the envelope limits (tuning.envelope.LIMITS). Units come from the
key's suffix or the comment on its dataclass field. tests/test_examples.py checks that the
committed docs/config_reference.md is this module's output.
"""

from __future__ import annotations

import contextlib
import inspect
import math
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
READERS = (
    "read_number",
    "read_numbers",
    "read_integer",
    "read_choice",
    "read_list",
    "read_number_list",
    "check_keys",
)
SUFFIX_UNITS = {"_deg": "deg", "_hz": "Hz", "_m_s": "m/s", "_w20": "m/s (W20)", "_s": "s"}
# Units of keys with no dataclass comment and no unit suffix.
UNITS = {
    "altitude": "m",
    "position": "m (z up)",
    "velocity": "m/s",
    "body_rates": "rad/s",
    "times": "s",
    "duration": "s",
    "dt": "s",
    "onset": "s",
    "onsets": "s",
    "fault_spacing": "s",
    "gust_amplitude": "m/s [x, y, z]",
    "gust_onset": "s",
    "gust_duration": "s",
    "gust": "m/s",
    "shear": "m/s (W20)",
    "offset": "thrust offset / (b Ω_max²)",
    "mass_scale": "flown / model",
    "inertia_scale": "flown / model",
    "windows": "s (window edges)",
    "sigma0": "in z units",
    "seeds": "count",
    "decimation": "steps per stored sample",
    "certify_members": "count",
    "members": "count (adversarial slots; 0: off)",
    "every": "optimiser steps",
    "starts": "count",
    "steps": "ascent steps",
    "iterations": "optimiser steps",
    "popsize": "0: CMA-ES's default",
    "sample": "0: the full product",
    "chunk_size": "0: from the memory",
    "realisation": "noise key fold_in(seed, this)",
    "faults[0].alpha": "remaining effectiveness (0: dead)",
    "objective.alpha": "CVaR level: the worst share of members",
    "objective.blend": "share of CVaR in a blend with the mean",
    "objective.min_bandwidth_ratio": "tuned / start fault-free attitude bandwidth below which "
    "the verdict flags a softened loop (0: off)",
} | {
    f"weights.{w}": "deg² s per unit of its term (tuning/objective.py)"
    for w in ("nominal", "altitude", "effort", "saturation", "activity", "crash", "false_alarm")
}
# What a reader checks by hand (no schema reader to record): said once, here.
NOTES = {
    "controller": "controller spec: tdc | indi | pid | px4, each with optional +wls +fdi +hold",
    "px4": "table: `params` (a PX4 .params file or airframe script) or `airframe` "
    "(typhoon_h480), then PX4 parameters by name, e.g. MC_ROLLRATE_P = 0.1 "
    "([docs/px4.md](px4.md))",
    "train_corners": "true | false (default): the training split flies the corners too",
    "vehicle.preset": "firefly (the default vehicle) | typhoon_h480 (PX4 SITL's, docs/px4.md)",
    "controllers": "list of controller specs; KIND:PATH flies the gains.json at PATH",
    "free": "list of declared gain names (`hexajax tune --list-gains`)",
    "faults": "fault sets: F1:3, F2:4:0.5, F3:2:-0.15, F4:5, patterns F1:* / F1:*+F1:*",
    "turbulence": "calm | light | moderate | severe, or Dryden W20 [m/s] from 0 to 50",
    "sensors": "sensor preset(s): ideal | typical | harsh",
    "drag": "true | false (false: no rotor H-force, rolling moment or airframe drag)",
    "layout": "PNPNPN | PPNNPN",
    "arm_angles_deg": "4 to 12 arm angles in [-360, 360] deg, with spin_signs",
    "spin_signs": "+1 or -1 per rotor (with arm_angles_deg)",
    "motor": "integer 1 .. number of rotors",
    "rate": '"abrupt", or the incipient fault\'s rate > 0 [1/s]',
    "reversed": "true | false (F4)",
    "accel_filter": "true | false (indi: true)",
    "remat": "true | false (checkpoint the reverse pass per block)",
    "corners": "true | false (the test split and the certification add the envelope's corners)",
    "envelope": "a table (below) or false",
    "start": "table of starting gains by name (see Gains)",
    "vehicle": "table (see [vehicle])",
    "inputs": "written by hexajax into a run's config.json: {file: SHA-256} of every file the "
    "config reads (`[px4] params`, a sweep's gains files); a resume refuses a file "
    "that changed since",
}


def _field_comments(cls) -> dict[str, str]:
    """{field: its trailing comment} of a dataclass's source (units are in these comments)."""
    try:
        lines = inspect.getsource(cls).splitlines()
    except (OSError, TypeError):
        return {}
    out = {}
    for line in lines:
        m = re.match(r"^    (\w+): [^#]*=[^#]*#\s*(.+)$", line)
        if m:
            out[m.group(1)] = m.group(2).strip()
    return out


def _unit(key: str, comments: dict, path: str = "") -> str:
    if path + key in UNITS:
        return UNITS[path + key]
    if key in comments:
        return comments[key]
    for suffix, unit in SUFFIX_UNITS.items():
        if key.endswith(suffix):
            return unit
    return UNITS.get(key, "")


@contextlib.contextmanager
def _recording(log: dict, tables: dict):
    """Wrap the schema's readers in every loaded hexajax/tuning module; record each call."""
    from hexajax import schema

    originals = {name: getattr(schema, name) for name in READERS}

    def wrap(name, f):
        signature = inspect.signature(f)

        def recorded(*args, **kwargs):
            a = signature.bind(*args, **kwargs)
            a.apply_defaults()
            a = dict(a.arguments)
            if name == "check_keys":
                tables.setdefault(a["path"], set()).update(a["allowed"])
            else:
                log.setdefault((a["path"], a["key"]), dict(a, reader=name))
            return f(*args, **kwargs)

        return recorded

    wrapped = {name: wrap(name, f) for name, f in originals.items()}
    patched = []
    for module in list(sys.modules.values()):
        if not getattr(module, "__name__", "").startswith(("hexajax", "tuning")):
            continue
        for name, f in originals.items():
            if getattr(module, name, None) is f:
                setattr(module, name, wrapped[name])
                patched.append((module, name, f))
    try:
        yield
    finally:
        for module, name, f in patched:
            setattr(module, name, f)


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


def _recorded(entry) -> tuple[str, str]:
    """(default, accepted values) of one recorded read."""
    r, lo, hi = entry["reader"], entry.get("lo"), entry.get("hi")
    bound = _bound(lo, hi, entry.get("lo_open", False))
    accepted = {
        "read_number": lambda: bound,
        "read_numbers": lambda: f"{entry.get('length')} numbers, each {bound}",
        "read_number_list": lambda: (
            f"{entry.get('min_length')} to {entry.get('max_length')} numbers, each {bound}"
        ),
        "read_integer": lambda: f"integer from {lo} to {hi}",
        "read_choice": lambda: " | ".join(entry["allowed"]),
        "read_list": lambda: f"non-empty list (at most {entry['max_length']})",
    }[r]()
    return _fmt(entry["default"]), accepted


def _gain(rng, default) -> tuple[str, str, str]:
    """(default, accepted values, unit and tuning range) of a declared gain."""
    scale = " × the model's inertia" if rng.per_inertia else ""
    tuning = f"tuned in [{rng.lo:g}, {rng.hi:g}]{scale}"
    return _fmt(default), rng.allowed, f"{rng.unit}; {tuning}"


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|")


def _rows(path, keys, log, declared, comments, tables) -> list[str]:
    rows = []
    for key in sorted(keys):
        if key in declared:
            default, accepted, unit = declared[key]
        elif (path, key) in log:
            default, accepted = _recorded(log[(path, key)])
            unit = _unit(key, comments, path)
            if key in NOTES and not unit and f"{path}{key}" not in NOTES:
                unit = NOTES[key]
        elif f"{path}{key}." in tables and key not in NOTES:
            default, accepted, unit = "—", f"table `[{path}{key}]` (below)", ""
        else:
            note = NOTES.get(f"{path}{key}", NOTES.get(key, "see the example config"))
            default, accepted, unit = "—", note, ""
        cells = (f"`{key}`", default, accepted, unit)
        rows.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    return rows


def _table(title, path, keys, log, declared=None, comments=None, tables=()) -> list[str]:
    head = [
        f"### {title}",
        "",
        "| key | default | accepted | unit / meaning |",
        "|---|---|---|---|",
    ]
    return head + _rows(path, keys, log, declared or {}, comments or {}, tables) + [""]


def _refusal(call) -> str:
    """What a hand-written check accepts, in its own words: the error it gives a bad value."""
    from hexajax.errors import ConfigError

    try:
        call()
    except ConfigError as e:
        return str(e).split("must be ", 1)[-1].split(", got")[0]
    raise AssertionError("the probe value was accepted")


def _vehicle_declared() -> dict:
    from hexajax.config import VEHICLE_SCALARS, _vehicle_bounds
    from hexajax.vehicle import VehicleParams

    comments = _field_comments(VehicleParams)
    out = {
        k: (
            _fmt(float(getattr(VehicleParams, k))),
            _bound(*_vehicle_bounds(k)),
            comments.get(k, ""),
        )
        for k in VEHICLE_SCALARS
    }
    from hexajax.config import read_vehicle

    v = VehicleParams.default()
    accepted = _refusal(lambda: read_vehicle({"vehicle": {"inertia": [-1.0, 1.0, 1.0]}}))
    out["inertia"] = (
        _fmt([float(x) for x in v.inertia]),
        f"3 numbers, each {accepted}",
        "[Ixx, Iyy, Izz] kg m²",
    )
    return out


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
    from hexajax.sensors import LIMITS, Sensors
    from hexajax.tunable import declared

    gains = declared(Sensors())
    comments = _field_comments(Sensors)
    switch = {"truth": "0 or 1"}  # config.read_sensors refuses anything between
    return {
        k: (
            "preset's",
            switch.get(k) or (_bound(lo, hi) if k not in gains else gains[k].allowed),
            comments.get(k, gains[k].unit if k in gains else ""),
        )
        for k, (lo, hi) in LIMITS.items()
    }


def _envelope_declared() -> dict:
    from tuning.envelope import DEFAULT_MEMBERS, LIMITS, MAX_MEMBERS, Envelope

    comments, d = _field_comments(Envelope), Envelope()
    out = {
        k: (
            _fmt(list(getattr(d, k))),
            f"[low, high], {lo:g} <= low <= high <= {hi:g}",
            comments.get(k, _unit(k, {})),
        )
        for k, (lo, hi) in LIMITS.items()
    }
    for split, n in DEFAULT_MEMBERS.items():
        out[split] = (str(n), f"integer from 1 to {MAX_MEMBERS}", "members drawn for the split")
    out["faults"] = ("every single F1 and F2 at 50 %", NOTES["faults"], "")
    out["sensors"] = (_fmt(list(d.sensors)), NOTES["sensors"], "")
    return out


def _simulate(lines):
    from hexajax import config
    from hexajax.control import PIDGains, TDCGains
    from hexajax.vehicle import VehicleParams
    from hexajax.wind import Wind

    log, tables = {}, {}
    with _recording(log, tables):
        cfg = config.load(EXAMPLES / "paper.toml")
        config.build(cfg)
        config.build({**cfg, "sensors": {"preset": "typical"}, "realisation": 0}, controller="pid")
    v = VehicleParams.default()
    motor = _refusal(lambda: config.build({"faults": [{"motor": 0}]}))
    declared = {"motor": ("—", motor, "rotor number")}
    lines += [
        "## `hexajax simulate --config FILE` (and `reproduce`, `acai`: `[vehicle]` only)",
        "",
        "Example: [`examples/paper.toml`](../examples/paper.toml).",
        "",
    ]
    lines += _table("top level", "", tables[""], log, tables=tables)
    lines += ["`[vehicle]`: see [its section](#vehicle) below.", ""]
    lines += _table(
        "[tdc] (also indi)", "tdc.", tables["tdc."], log, _gains_declared(TDCGains.paper(v), True)
    )
    lines += _table("[pid]", "pid.", tables["pid."], log, _gains_declared(PIDGains.paper(v), True))
    for title, path in (
        ("[commands]", "commands."),
        ("[[faults]]", "faults[0]."),
        ("[initial]", "initial."),
        ("[flown]", "flown."),
    ):
        lines += _table(title, path, tables[path], log, declared)
    lines += _table("[wind]", "wind.", tables["wind."], log, comments=_field_comments(Wind))
    lines += _table(
        '[sensors] (or `sensors = "typical"`)',
        "sensors.",
        tables["sensors."],
        log,
        _sensors_declared(),
    )


def _tune(lines):
    from hexajax.ensemble import Flight
    from tuning import config
    from tuning.ensemble import SPLITS

    log, tables = {}, {}
    with _recording(log, tables):
        config.build(_toml(EXAMPLES / "tune.toml"))
        config.build({"sensors": "typical"})
    lines += [
        "## `hexajax tune --config FILE`",
        "",
        "Example, every key explained: [`examples/tune.toml`](../examples/tune.toml). "
        "A preset (`quick`, `paper`, `full`) sets the defaults; the file overrides them. "
        "Defaults below are the `quick` preset's.",
        "",
    ]
    lines += _table("top level", "", tables[""], log, tables=tables)
    lines += ["`[start]`: any gain of [Gains](#gains) by name. `[vehicle]`: [below](#vehicle).", ""]
    lines += _table("[flight]", "flight.", tables["flight."], log, comments=_field_comments(Flight))
    for s in SPLITS:
        lines += _table(
            f"[{s}] (Cartesian splits, `envelope = false`)", f"{s}.", tables[f"{s}."], log
        )
    from tuning.config import PRESETS, OptimizerSettings
    from tuning.minmax import Alternation

    quick = PRESETS["quick"]
    declared = {  # tables read from their declarations (hexajax.fields)
        "optimizer": declared_rows(OptimizerSettings, quick.get("optimizer")),
        "adversarial": declared_rows(Alternation, quick.get("adversarial")),
    }
    for name in ("weights", "objective", "optimizer", "cmaes", "adversarial"):
        lines += _table(f"[{name}]", f"{name}.", tables[f"{name}."], log, declared.get(name))
    lines += _table(
        "[envelope] (also `hexajax certify --envelope FILE`)",
        "envelope.",
        tables["envelope."],
        log,
        _envelope_declared(),
    )


def _toml(path):
    from hexajax.userfiles import load_toml

    return load_toml(path, "--config")


def _sweep(lines):
    from hexajax.sweep import config

    log, tables = {}, {}
    with _recording(log, tables):
        config.build(_toml(EXAMPLES / "sweep.toml"), base_dir=EXAMPLES)
    lines += [
        "## `hexajax sweep --config FILE`",
        "",
        "Example: [`examples/sweep.toml`](../examples/sweep.toml). Each `[axes]` key is a "
        "list of values (`seeds`: a count); the sweep flies their product.",
        "",
    ]
    lines += _table("top level", "", tables[""], log, tables=tables)
    lines += _table("[axes]", "axes.", tables["axes."], log)


def _batch_and_vehicle(lines):
    from hexajax.config import VEHICLE_KEYS
    from tuning.variants import EXTRA, INERTIA_COLUMNS, MAX_VARIANTS

    vehicle = _vehicle_declared()
    from tuning.variants import NAME, _vehicle

    def refused(column):
        return _refusal(lambda: _vehicle({column: -1.0}, {}, "row"))

    extra = {
        "name": ("row number", f"matches `{NAME.pattern}`", "the variant's name"),
        "thrust_to_weight": (
            "—",
            refused("thrust_to_weight"),
            "sets rotor_speed_max for this thrust-to-weight ratio",
        ),
    }
    extra |= {c: ("—", refused(c), "kg m² (one entry of `inertia`)") for c in INERTIA_COLUMNS}
    assert set(extra) == set(EXTRA), "a --batch column without a description"
    lines += [
        "## `hexajax tune --batch FILE` columns",
        "",
        f"A CSV (or TOML `[[variant]]` tables) of at most {MAX_VARIANTS} rows; example "
        "[`examples/variants.csv`](../examples/variants.csv). Columns: any `[vehicle]` key "
        "(below) and these, which exist only here:",
        "",
    ]
    lines += _table("--batch only", "batch.", set(extra), {}, extra)
    lines += [
        '<a id="vehicle"></a>',
        "",
        "## `[vehicle]` (every command)",
        "",
        "Defaults: the AscTec Firefly-class hexacopter of docs/physics.md; optional rotor "
        "terms (docs/physics.md §3) are off at their defaults.",
        "",
    ]
    lines += _table("[vehicle]", "vehicle.", VEHICLE_KEYS, {}, vehicle)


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
    lines += _table("declared gains", "gains.", set(declared), {}, declared)


def declared_rows(cls, preset: dict | None = None) -> dict:
    """{key: (default, accepted, unit / meaning)} of a table declared with
    ``fields.declared`` (issue 30's form: walked, not probed); ``preset``: the values a preset
    gives instead of the declared defaults."""
    import dataclasses

    out = {}
    for f in dataclasses.fields(cls):
        spec = f.metadata.get("schema")
        if spec is None:
            continue
        default = (preset or {}).get(f.name, getattr(cls(), f.name))
        if spec.choices and isinstance(default, str):
            accepted = " | ".join(spec.choices)
        elif spec.choices:
            accepted = "list of: " + " | ".join(spec.choices)
        elif isinstance(default, int) and not isinstance(default, bool):
            accepted = f"integer from {int(spec.lo)} to {int(spec.hi)}"
        elif isinstance(default, bool):
            accepted = "true | false"
        else:
            accepted = _bound(spec.lo, spec.hi, spec.lo_open)
        meaning = f"{spec.unit}; {spec.doc}" if spec.unit else spec.doc
        out[f.name] = (
            _fmt(list(default) if isinstance(default, tuple) else default),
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
    lines += _table("[identify]", "identify.", set(declared), {}, declared)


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
    lines += _table("[certify]", "certify.", set(declared), {}, declared)


def render() -> str:
    lines = [
        "# Config key reference",
        "",
        "Generated by `python -m hexajax.reference > docs/config_reference.md` from the "
        "readers' own checks (hexajax/reference.py); do not edit by hand. Every key is "
        "optional; — means no single default (the preset, the example's flight or a "
        "table of its own gives it). A bad value is one line naming the key, exit status "
        "2. Ranges that depend on the flight (an onset within its "
        "duration, a motor number within the rotor count) are shown for the example "
        "config. A file that a config names (`[px4] params`, a sweep's `KIND:PATH` "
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
