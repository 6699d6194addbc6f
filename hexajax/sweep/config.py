"""Sweep configs: a preset (quick, full) overridden by a TOML file, validated before anything
compiles; every error is one line naming the key (``ConfigError``).

Schema (all keys optional; see ``examples/sweep.toml``)::

    preset = "quick"
    seed = 0                   # turbulence keys (common random numbers across controllers)
    duration = 6.0             # [s] per flight
    dt = 0.01
    fault_spacing = 1.0        # [s] between the faults of a multi-fault set
    manoeuvre = "hold"         # hold: level attitude at 10 m; steps: the tuning manoeuvre
    success_rms_deg = 5.0      # success: no crash and post-fault roll and pitch RMS below this
    sample = 0                 # > 0: a uniform random sample (without replacement) of the product
    chunk_size = 0             # members per compiled call; 0: from the available memory
    controllers = ["pid", "tdc"]   # also "indi", "tdc+fdi", "pid+wls+hold" (hexajax.control.
                               # features); "SPEC:PATH/gains.json" flies tuned gains
    [vehicle]                  # the vehicle flown (as in simulate configs; default Firefly)
    [axes]
    faults = ["none", "F1:*", "F1:*+F1:*", "F2:*:0.5"]   # patterns of hexajax.fault_sets
    onsets = [2.0]             # [s]
    turbulence = ["calm", "light", "moderate", "severe"] # or W20 in m/s
    gust = [0.0, 3.0]          # [m/s] 1−cos gust along the mean wind, 0.5 s after the onset
    shear = [0.0]              # [m/s] mean wind at 20 ft
    seeds = 1                  # turbulence seeds per case
    mass_scale = [1.0]
    inertia_scale = [1.0]
    thrust_scale = [1.0]       # flown / model rotor thrust and torque coefficients
    motor_lag_scale = [1.0]    # flown / model motor time constant
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from hexajax import fault_sets, memory
from hexajax.config import read_vehicle, vehicle_table
from hexajax.errors import ConfigError
from hexajax.fields import SEED_MAX, declared
from hexajax.modes import MANOEUVRES, Manoeuvre
from hexajax.schema import (
    GUST_MAX,
    PATTERNS_ACCEPTED,
    POST_FAULT_MIN_S,
    SHEAR_MAX,
    apply_preset,
    number_list,
    parse_patterns,
    read,
    read_list,
    read_table,
    scale_list,
    show,
    turbulence_levels,
    turbulence_list,
    whole_steps,
)
from hexajax.sensors import parse_presets
from hexajax.userfiles import record_inputs
from hexajax.validity import check_flight
from hexajax.vehicle import VehicleParams

MAX_FLIGHTS = 10_000_000  # per sweep (and per sample); memory is checked against the machine
MAX_PRODUCT = 10**15  # the product a sample may be drawn from
MAX_SEEDS = 100_000
MAX_CHUNK = 65_536


@dataclasses.dataclass(frozen=True)
class SweepSettings:
    """The top-level numbers of a sweep config (its ``controllers``, ``[axes]`` and
    ``[vehicle]`` are read apart)."""

    seed: int = declared(0, 0, SEED_MAX, doc="turbulence keys (common random numbers)")
    duration: float = declared(6.0, 1.0, 600.0, "s", "per flight")
    dt: float = declared(0.01, 1e-3, 0.05, "s", "time step; duration is whole steps of it")
    fault_spacing: float = declared(1.0, 0.0, 60.0, "s", "between the faults of a set")
    manoeuvre: Manoeuvre = declared(
        "hold", doc="hold: level at 10 m; steps: the tuning manoeuvre", choices=MANOEUVRES
    )
    success_rms_deg: float = declared(
        5.0, 0.0, 90.0, "deg", "success: no crash, post-fault roll/pitch RMS below", lo_open=True
    )
    sample: int = declared(0, 0, MAX_FLIGHTS, doc="> 0: a uniform random sample of the product")
    chunk_size: int = declared(0, 0, MAX_CHUNK, doc="members per compiled call; 0: from memory")


@dataclasses.dataclass(frozen=True)
class Axes:
    """``[axes]``: each a list of values (``seeds``: a count); the sweep flies their product."""

    faults: tuple[str, ...] = declared(
        ("none",),
        doc="patterns of hexajax.fault_sets",
        parse=parse_patterns,
        accepted=PATTERNS_ACCEPTED,
    )
    onsets: tuple[float, ...] = number_list(
        (2.0,), 0.0, 600.0, "s", "first fault (the last <= duration - 1 s)"
    )
    turbulence: tuple[float, ...] = turbulence_list("light")
    gust: tuple[float, ...] = number_list(
        (0.0,), 0.0, GUST_MAX, "m/s", "1−cos gust along the mean wind"
    )
    shear: tuple[float, ...] = number_list(
        (0.0,), 0.0, SHEAR_MAX, "m/s (W20)", "mean wind at 20 ft"
    )
    seeds: int = declared(1, 1, MAX_SEEDS, doc="turbulence seeds per case")
    mass_scale: tuple[float, ...] = scale_list("mass")
    inertia_scale: tuple[float, ...] = scale_list("inertia")
    thrust_scale: tuple[float, ...] = scale_list("rotor thrust and torque coefficients")
    motor_lag_scale: tuple[float, ...] = scale_list("motor time constant")
    sensors: tuple[str, ...] = declared(
        ("ideal",), parse=parse_presets, accepted="list of ideal | typical | harsh"
    )


AXES = tuple(f.name for f in dataclasses.fields(Axes))
_SETTINGS = {f.name for f in dataclasses.fields(SweepSettings)}
TOP_KEYS = _SETTINGS | {
    "inputs",
    "preset",
    "controllers",
    "axes",
    "vehicle",
}


@dataclasses.dataclass(frozen=True)
class Preset:
    """What a sweep preset sets (``hexajax.schema.preset_table``): the flight's length, the
    controllers compared and the axes; a config overrides any of them."""

    duration: float
    controllers: tuple[str, ...]
    axes: Axes


_COMMON_FAULTS = ("none", "F1:*", "F1:*+F1:*", "F2:*:0.25", "F2:*:0.5", "F2:*:0.75")
_LEVELS = turbulence_levels(("calm", "light", "moderate", "severe"), "")
PRESETS = {
    "quick": Preset(
        6.0,
        ("pid", "tdc"),
        Axes(faults=_COMMON_FAULTS, turbulence=_LEVELS, seeds=3, mass_scale=(0.9, 1.0, 1.1)),
    ),
    "full": Preset(
        8.0,
        ("pid", "tdc"),
        Axes(
            faults=_COMMON_FAULTS + ("F3:*:-0.1", "F4:*"),
            onsets=(2.0, 3.0),
            turbulence=_LEVELS,
            gust=(0.0, 3.0),
            seeds=4,
            mass_scale=(0.9, 1.0, 1.1),
            inertia_scale=(0.9, 1.0, 1.1),
        ),
    ),
}


@dataclasses.dataclass(frozen=True)
class Controller:
    name: str  # column value in the results
    kind: str  # controller spec: KIND[+FEATURE...] (hexajax.control.features), e.g. "tdc+fdi"
    gains_file: str | None = None


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    preset: str
    seed: int
    duration: float
    dt: float
    fault_spacing: float
    manoeuvre: Manoeuvre
    success_rms_deg: float
    sample: int
    chunk_size: int
    controllers: tuple[Controller, ...]
    faults: tuple[str, ...]  # expanded fault sets
    onsets: tuple[float, ...]
    turbulence: tuple[float, ...]
    gust: tuple[float, ...]
    shear: tuple[float, ...]
    seeds: int
    mass_scale: tuple[float, ...]
    inertia_scale: tuple[float, ...]
    thrust_scale: tuple[float, ...]
    motor_lag_scale: tuple[float, ...]
    sensors: tuple[str, ...]  # sensor presets (hexajax.sensors)
    raw: dict
    vehicle: VehicleParams = dataclasses.field(default_factory=VehicleParams.default)
    base_dir: Path = dataclasses.field(default_factory=Path.cwd)  # resolves KIND:FILE paths

    @property
    def product_size(self) -> int:
        sizes = [
            len(self.controllers),
            len(self.faults),
            len(self.onsets),
            len(self.turbulence),
            len(self.gust),
            len(self.shear),
            self.seeds,
            len(self.mass_scale),
            len(self.inertia_scale),
            len(self.thrust_scale),
            len(self.motor_lag_scale),
            len(self.sensors),
        ]
        return math.prod(sizes)

    @property
    def size(self) -> int:
        return min(self.sample, self.product_size) if self.sample else self.product_size


def _faults(patterns, n_rotors):
    out = []
    for pattern in patterns:
        try:
            out += fault_sets.expand(pattern, n_rotors)
        except (fault_sets.FaultSpecError, TypeError) as e:
            raise ConfigError(f"axes.faults: {e}") from None
    if len(set(out)) != len(out):
        dup = sorted({f for f in out if out.count(f) > 1})
        raise ConfigError(f"axes.faults: fault sets listed twice: {', '.join(dup[:5])}")
    return tuple(out)


def _controllers(table, base_dir: Path):
    from hexajax import gains_file
    from hexajax.control.features import FEATURES, canonical, parse

    kinds = gains_file.KINDS
    allowed = (
        f"{', '.join(kinds)}, each with optional +{' +'.join(FEATURES)} (e.g. tdc+fdi), "
        "or SPEC:FILE (a gains.json of that controller)"
    )
    value = read_list(table, "controllers", "", ["tdc"], f" of {allowed}", 16)
    out: list = []
    given: dict[str, str] = {}
    for entry in value:
        spec, _, file = entry.partition(":") if isinstance(entry, str) else ("", "", "")
        try:
            kind, features = parse(spec)
        except ValueError as e:
            raise ConfigError(f"controllers: {e}") from None
        if kind not in kinds or (":" in entry and not file):
            raise ConfigError(f"controllers: unknown {show(entry)}; allowed: {allowed}")
        spec = canonical(kind, features)  # tdc+hold+fdi and tdc+wls+fdi+hold: tdc+fdi+hold
        if not file:
            out.append(Controller(spec, spec))
            given.setdefault(spec, entry)
            continue
        try:
            path = Path(file).expanduser()
        except RuntimeError:  # ~user of a user this machine does not have
            raise ConfigError(
                f"controllers: {show(entry)}: cannot expand {file.split('/')[0]!r} "
                "(no such user's home directory)"
            ) from None
        path = path if path.is_absolute() else base_dir / path
        gains_file.read(path, gains_file.paper_controller(spec), what="controllers")  # now
        # a tune's RUN/gains.json is named by its run, a batch's RUN/gains/NAME.json by variant
        label = path.stem if path.parent.name == "gains" else (path.parent.name or path.stem)
        out.append(Controller(f"{spec}-{label}", spec, str(path)))
        given.setdefault(out[-1].name, entry)
    names = [c.name for c in out]
    twice = next((n for n in names if names.count(n) > 1), None)
    if twice is not None:
        first, second = given[twice], value[len(names) - 1 - names[::-1].index(twice)]
        same = "is listed twice" if first == second else f"and {show(second)} are one controller"
        raise ConfigError(f"controllers: {show(first)} {same} ({twice}); list each once")
    return tuple(out)


def build(
    cfg: dict | None = None,
    preset: str | None = None,
    base_dir: Path | None = None,
    vehicle: VehicleParams | None = None,
    sensors: str | None = None,
) -> SweepConfig:
    """A validated SweepConfig; ``base_dir`` resolves relative gains paths (the config's folder);
    ``vehicle`` (Python) replaces the config's ``[vehicle]`` and ``sensors`` (CLI) its sensors
    axis, both recorded in ``raw``."""
    name, merged = apply_preset(cfg, PRESETS, TOP_KEYS, preset)
    merged["preset"] = name
    if sensors is not None:
        merged["axes"] = {**read_table(merged, "axes"), "sensors": [sensors]}
    if vehicle is not None:
        merged["vehicle"] = vehicle_table(vehicle)
    vehicle = read_vehicle(merged)
    n_rotors = vehicle.n_rotors
    axes = read(read_table(merged, "axes"), Axes, "axes.")
    top = read({k: v for k, v in merged.items() if k in _SETTINGS}, SweepSettings, "")
    duration, dt, spacing = top.duration, top.dt, top.fault_spacing
    whole_steps(duration, dt)
    faults = _faults(axes.faults, n_rotors)
    onsets = axes.onsets
    longest = max(len(fault_sets.parse(f, n_rotors)) for f in faults)
    last = max(onsets) + spacing * (max(longest, 1) - 1)
    if last > duration - POST_FAULT_MIN_S:
        raise ConfigError(
            f"axes.onsets: the last fault of a set starts at {last:g} s "
            f"(onset {max(onsets):g} s + {max(longest - 1, 0)} × {spacing:g} s); "
            f"success is judged on at least {POST_FAULT_MIN_S:g} s after it, so "
            f"it must be <= duration - {POST_FAULT_MIN_S:g} = "
            f"{duration - POST_FAULT_MIN_S:g} s"
        )
    controllers = _controllers(merged, base_dir or Path.cwd())
    # The run's identity covers the gains files it flies (a resume refuses an edited one).
    record_inputs(merged, [c.gains_file for c in controllers if c.gains_file])
    built = SweepConfig(
        preset=name,
        seed=top.seed,
        duration=duration,
        dt=dt,
        fault_spacing=spacing,
        manoeuvre=top.manoeuvre,
        success_rms_deg=top.success_rms_deg,
        sample=top.sample,
        chunk_size=top.chunk_size,
        controllers=controllers,
        faults=faults,
        onsets=onsets,
        turbulence=axes.turbulence,
        gust=axes.gust,
        shear=axes.shear,
        seeds=axes.seeds,
        mass_scale=axes.mass_scale,
        inertia_scale=axes.inertia_scale,
        thrust_scale=axes.thrust_scale,
        motor_lag_scale=axes.motor_lag_scale,
        sensors=axes.sensors,
        raw=merged,
        vehicle=vehicle,
        base_dir=Path(base_dir or Path.cwd()).resolve(),
    )
    from hexajax import gains_file

    for c in built.controllers:
        if c.gains_file:  # each file named in its own messages
            flown = gains_file.read(
                c.gains_file, gains_file.paper_controller(c.kind), "controllers", dt=dt
            )
            check_flight(
                vehicle, dt, controllers=[flown], source=f"controllers: {c.gains_file}: px4."
            )
    check_flight(vehicle, dt, {f"axes.sensors: {n} (its gyro_cutoff_hz)": n for n in built.sensors})
    _check_size(built)
    return built


ROW_BYTES = 2048  # host memory per flight: plan row, metrics, results table and its copies


def _check_size(cfg: SweepConfig) -> None:
    """Refuse, before anything runs, a sweep too large to sample or to hold its results."""
    if cfg.product_size > MAX_PRODUCT:
        raise ConfigError(
            f"axes: the product has {cfg.product_size:.3g} flights; at most "
            f"{MAX_PRODUCT:.0e}, even with a sample"
        )
    if cfg.size > MAX_FLIGHTS:
        raise ConfigError(
            f"axes: {cfg.size:,} flights; at most {MAX_FLIGHTS:,} per sweep (use "
            "sample = N, or split the sweep)"
        )
    memory.require(
        cfg.size * ROW_BYTES, f"the tables of {cfg.size:,} flights", "axes", have=memory.host()
    )
