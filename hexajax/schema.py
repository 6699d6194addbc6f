"""The schema layer shared by every config (simulate, tune, sweep) and input file: typed
readers that return a validated value or raise one ``ConfigError`` line naming the key and
what is allowed, the preset mechanism, and the physical limits every command applies.

A reader takes the table, the key, the key's path prefix for the message (``"wind."``) and a
default (``None``: required)::

    read_number(t, "shear_w20", "wind.", 0.0, 0.0, SHEAR_MAX)  # -> float
"""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np

from hexajax.errors import ConfigError
from hexajax.fields import SEED_MAX, declared, specs
from hexajax.wind import TURBULENCE_W20

POST_FAULT_MIN_S = 1.0  # [s] flown after the last fault, for any verdict on it (tune, sweep)
SHEAR_MAX = 30.0  # [m/s] mean wind at 20 ft (a gale)
GUST_MAX = 20.0  # [m/s] per component


def read_number(table, key, path, default, lo=-math.inf, hi=math.inf, lo_open=False, unit=""):
    value = table.get(key, default)
    name = f"{path}{key}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{name}: expected a number, got {show(value)}")
    given = value
    try:
        value = float(value)
    except OverflowError:  # an integer beyond any float: out of every range
        value = math.inf
    too_low = value <= lo if lo_open else value < lo
    if not math.isfinite(value) or too_low or value > hi:
        bound = f"> {lo}" if lo_open else f">= {lo}"
        allowed = f"{bound}" + (f" and <= {hi}" if math.isfinite(hi) else "")
        allowed += f" {unit}" if unit else ""
        raise ConfigError(f"{name}: must be {allowed}, got {show(given)}")
    return value


def whole_steps(duration: float, dt: float, name: str = "duration", dt_name: str = "dt") -> int:
    """The steps of a flight of ``duration`` at ``dt``: a whole number of them, the derived check
    of every command's flight (one ConfigError naming the duration's ``name`` otherwise)."""
    steps = duration / dt
    if abs(steps - round(steps)) > 1e-6:
        raise ConfigError(
            f"{name}: must be a whole number of steps of {dt_name} = {dt!r}, got {duration!r}"
        )
    return round(steps)


def show(value, limit: int = 40) -> str:
    """repr of a user's value, cut to one short line (a 400-digit number stays readable)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def beyond(value: float, bound: float) -> str:
    """``value`` with just the digits that show it on its side of ``bound`` (45.0000005 against
    45, not 45)."""
    for digits in range(6, 18):
        text = f"{value:.{digits}g}"
        if float(text) != bound and (float(text) < bound) == (value < bound):
            return text
    return repr(value)


def read_numbers(table, key, path, default, length, lo=-math.inf, hi=math.inf, lo_open=False):
    value = table.get(key, default)
    name = f"{path}{key}"
    if not isinstance(value, (list, tuple)) or len(value) != length:
        raise ConfigError(f"{name}: expected a list of {length} numbers, got {show(value)}")
    return np.array([read_number({key: v}, key, path, None, lo, hi, lo_open) for v in value])


def read_gain(table, key, path, rng, width: int, default=None):
    """A declared gain (``hexajax.tunable.Range``) within its valid range (its declaration,
    ``rng.spec``): a float, or a list of ``width`` numbers ([roll, pitch]) as an array."""
    s = rng.spec
    if width > 1:
        return read_numbers(table, key, path, default, width, s.lo, s.hi, s.lo_open)
    return read_number(table, key, path, default, s.lo, s.hi, s.lo_open)


def read_number_list(
    table, key, path, default, lo=-math.inf, hi=math.inf, min_length=1, max_length=10_000
):
    """A list of ``min_length``..``max_length`` numbers in [lo, hi], as a float array."""
    value = table.get(key, default)
    name = f"{path}{key}"
    if not isinstance(value, (list, tuple)) or not min_length <= len(value) <= max_length:
        raise ConfigError(
            f"{name}: expected a list of {min_length} to {max_length} numbers, got {show(value)}"
        )
    return np.array([read_number({key: v}, key, path, None, lo, hi) for v in value])


def read_list(table, key, path, default, what="", max_length=10_000):
    """A non-empty list (``what``: what its entries are, for the message)."""
    value = table.get(key, default)
    if not isinstance(value, list) or not value:
        raise ConfigError(f"{path}{key}: expected a non-empty list{what}, got {show(value)}")
    if len(value) > max_length:
        raise ConfigError(f"{path}{key}: at most {max_length} entries, got {len(value)}")
    return value


PATTERNS_ACCEPTED = "fault sets: none, F1:3, F2:4:0.5, F3:2:-0.15, F4:5, patterns F1:* / F1:*+F1:*"


def parse_patterns(table, key, where, spec=None) -> tuple[str, ...]:
    """A declared field's fault patterns, as given (hexajax.fault_sets expands them for the
    vehicle's rotors, once its rotor count is known)."""
    return tuple(read_list(table, key, where, None, " of fault sets", 1000))


def parse_distinct(table, key, where, spec) -> tuple[float, ...]:
    """A declared field's non-empty list of distinct numbers, each within the declaration."""
    given = read_list(table, key, where, None, " of numbers")
    values = [read_number({key: v}, key, where, None, spec.lo, spec.hi) for v in given]
    return distinct(f"{where}{key}", given, values)


def number_list(default: tuple[float, ...], lo: float, hi: float, unit: str, doc: str):
    """A declared field: a list of distinct numbers, each in [lo, hi] (a sweep's axis, a tune
    split's)."""
    accepted = f"list of distinct numbers, each >= {lo:g} and <= {hi:g}"
    return declared(default, lo, hi, unit, doc, parse=parse_distinct, accepted=accepted)


def scale_list(what: str):
    """A declared list axis of flown / model scales of ``what`` (default [1]; a sweep's, a tune
    split's)."""
    return number_list((1.0,), 0.5, 2.0, "flown / model", what)


def distinct(name, given, values) -> tuple:
    """``values`` (parsed from the list ``given``) if no two are one value ("off" and "calm",
    2 and 2.0 would fly every case twice)."""
    for i, v in enumerate(values):
        if v in values[:i]:
            first = given[values.index(v)]
            same = "is listed twice" if first == given[i] else f"and {show(given[i])} are one value"
            raise ConfigError(f"{name}: {show(first)} {same} ({v:g}); list each once")
    return tuple(values)


def read_integer(table, key, path, default, lo, hi=SEED_MAX):
    value = table.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ConfigError(f"{path}{key}: must be an integer from {lo} to {hi}, got {show(value)}")
    return value


def read_string(table, key, path, default, what):
    value = table.get(key, default)
    if not isinstance(value, str):
        raise ConfigError(f"{path}{key}: expected {what} (a string), got {show(value)}")
    return value


def merge_tables(base: dict, override: dict) -> dict:
    """``base`` with ``override`` laid over it, sub-tables merged key by key (copies)."""
    out = copy.deepcopy(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge_tables(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def apply_preset(cfg: dict | None, presets: dict, top_keys, preset: str | None = None):
    """(preset name, the preset's table with the rest of ``cfg`` laid over it): the name is the
    ``preset`` argument (a CLI option), else cfg's ``preset``, else the first preset. A preset
    is an instance (``preset_table``)."""
    cfg = dict(cfg or {})
    check_keys(cfg, top_keys, "")
    name = preset or read_choice(cfg, "preset", "", next(iter(presets)), tuple(presets))
    user = {k: v for k, v in cfg.items() if k != "preset"}
    return name, merge_tables(preset_table(presets[name]), user)


def toml_value(value, spec=None):
    """``value`` as TOML writes it: lists for tuples and arrays, plain numbers; ``spec``: the
    field's declaration, whose ``write`` names what it can (a W20 as its turbulence level)."""
    if spec is not None and spec.write is not None:
        return spec.write(value)
    if isinstance(value, (list, tuple)):
        return [toml_value(v) for v in value]
    if hasattr(value, "shape"):  # numpy or jax: a number or a nested list
        return np.asarray(value).tolist()
    return value


def table(instance) -> dict:
    """The table of a declared dataclass that ``read`` turns back into ``instance``: each field
    whose value is not its class default (the inverse of ``read(t, cls, where)``)."""
    default = type(instance)()
    out = {}
    for name, spec in specs(type(instance)).items():
        value = toml_value(getattr(instance, name), spec)
        if value != toml_value(getattr(default, name), spec):
            out[name] = value
    return out


def preset_table(preset) -> dict:
    """A preset instance as the config it stands for: each declared-dataclass field a table of
    what it changes (``table``), each other field a top-level value."""
    out = {}
    for f in dataclasses.fields(preset):
        value = getattr(preset, f.name)
        if not dataclasses.is_dataclass(value):
            out[f.name] = toml_value(value)
        elif changed := table(value):
            out[f.name] = changed
    return out


TURBULENCE_LEVELS = {"calm": 0.0, **TURBULENCE_W20}
TURBULENCE_ALIASES = {"off": "calm"}  # the word the first simulate configs used
TURBULENCE_MAX = 50.0  # [m/s] W20; "severe" is 23 m/s


TURBULENCE_ACCEPTED = f"{' | '.join(TURBULENCE_LEVELS)}, or W20 from 0 to {TURBULENCE_MAX:g} m/s"


def turbulence_level(v, path) -> float:
    """Dryden W20 [m/s] of a level name (calm, light, moderate, severe) or a number."""
    if isinstance(v, str):
        name = TURBULENCE_ALIASES.get(v, v)
        if name not in TURBULENCE_LEVELS:
            raise ConfigError(
                f"{path}turbulence: unknown {show(v)}; allowed: "
                f"{', '.join(TURBULENCE_LEVELS)} or W20 in m/s"
            )
        return TURBULENCE_LEVELS[name]
    return read_number({"turbulence": v}, "turbulence", path, None, 0.0, TURBULENCE_MAX)


def turbulence_levels(values, path) -> tuple:
    return tuple(turbulence_level(v, path) for v in values)


def parse_turbulences(table, key, where, spec=None) -> tuple[float, ...]:
    """A declared field's list of distinct turbulence levels (names or W20 in m/s)."""
    given = read_list(table, key, where, None)
    return distinct(f"{where}{key}", given, list(turbulence_levels(given, where)))


def turbulence_names(levels) -> list:
    """W20s as a config lists them: a level's name where one is exactly that W20."""
    names = {w20: name for name, w20 in reversed(TURBULENCE_LEVELS.items())}
    return [names.get(w20, w20) for w20 in levels]


def turbulence_list(*names: str):
    """A declared field: a list of distinct turbulence levels, default the levels ``names``."""
    accepted = f"list of {TURBULENCE_ACCEPTED}"
    return declared(
        turbulence_levels(names, ""),
        unit="m/s (W20)",
        doc="Dryden intensity",
        parse=parse_turbulences,
        accepted=accepted,
        write=turbulence_names,
    )


def read_choice(table, key, path, default, allowed):
    value = table.get(key, default)
    if not isinstance(value, str) or value not in allowed:
        raise ConfigError(f"{path}{key}: unknown {show(value)}; allowed: {', '.join(allowed)}")
    return value


def read_table(config, key, path=""):
    value = config.get(key, {})
    if not isinstance(value, dict):
        raise ConfigError(f"{path}{key}: expected a table, got {show(value)}")
    return value


def check_keys(table, allowed, path):
    for key in table:
        if key not in allowed:
            where = path.rstrip(".") or "config"
            raise ConfigError(
                f"{where}: unknown key {show(key)}; allowed: {', '.join(sorted(allowed))}"
            )


# --- declared fields (hexajax.fields), read ------------------------------------------------


def read(table: dict, cls, where: str, spelling=None, base=None):
    """An instance of the dataclass ``cls`` from ``table``: every key declared, every value
    within its declaration, each missing key at its default; one ``ConfigError`` line naming
    ``where`` + key otherwise. ``spelling``: the key of each field name in ``table`` (the
    command line's ``k-sigma`` for ``k_sigma``); default the name itself. ``base``: the
    instance whose values are the defaults (a preset's), default ``cls()``."""
    spell = spelling or (lambda name: name)
    base = cls() if base is None else base
    declared = {spell(name): (name, spec) for name, spec in specs(cls).items()}
    check_keys(table, set(declared), where)
    values = {}
    for key, (name, spec) in declared.items():
        if key in table:
            values[name] = read_field(table, key, where, spec, getattr(base, name))
    return dataclasses.replace(base, **values)


def read_field(table, key, where, spec, default):
    """``table[key]`` read by its declaration ``spec`` (hexajax.fields.Declared)."""
    if spec.parse is not None:
        return spec.parse(table, key, where, spec)
    if spec.length:
        values = read_numbers(table, key, where, None, spec.length, spec.lo, spec.hi, spec.lo_open)
        return tuple(float(v) for v in values)
    if spec.choices and isinstance(default, str):
        return read_choice(table, key, where, None, spec.choices)
    if spec.choices:
        entries = table[key]
        if not isinstance(entries, list):
            raise ConfigError(f"{where}{key}: expected a list of names, got {show(entries)}")
        for entry in entries:
            read_choice({key: entry}, key, where, None, spec.choices)
        return tuple(entries)
    if isinstance(default, bool):
        if not isinstance(table[key], bool):
            raise ConfigError(f"{where}{key}: expected true or false, got {show(table[key])}")
        return table[key]
    if isinstance(default, int) or spec.integer:
        value = read_integer(table, key, where, None, int(spec.lo), int(spec.hi))
        return value if isinstance(default, int) else float(value)
    return read_number(table, key, where, None, spec.lo, spec.hi, spec.lo_open, unit=spec.unit)
