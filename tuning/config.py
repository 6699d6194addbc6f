"""Tuning configs: a preset (quick, paper, full) overridden by a TOML file, validated in one pass
before anything is compiled. Every error is a one-line ``ConfigError`` naming the key.

Schema (all keys optional; see ``examples/tune.toml``)::

    preset = "quick"            # the base the rest overrides
    method = "adam"             # adam (gradient descent with optax) | cmaes | random
    seed = 0                    # noise keys of every split, and the baselines' sampling
    sensors = "ideal"           # sensor preset of train and validation; test flies it and, for
                                # typical, harsh too (hexajax.sensors); a split's list overrides
    controller = "tdc"          # tdc (the paper's command form) | indi (TDC.indi) | pid, with
                                # optional features: "tdc+fdi", "pid+wls+hold" (control.features)
    free = ["omega_n", "zeta", "b_hat_inv"]   # any declared gain, dotted: tdc.tau, pid.angle_gain,
                                # outer.climb_kp, sensors.gyro_cutoff_hz (tuning/params.py;
                                # `hexajax tune --list-gains`); default for pid: angle, rate;
                                # training with sensors adds tau (tdc, indi) and
                                # sensors.gyro_cutoff_hz (not px4)
    [start]                     # starting gains by name, [roll, pitch] or a number (default:
                                # the paper's, with the command-form TDC's B̂⁻¹ scaled into
                                # the training sensors' stable range)
    [flight]                    # duration, dt, fault_spacing, shear_w20, gust_amplitude, ...
    [train] / [validation] / [test]   # faults, onsets, turbulence, seeds, mass_scale,
                                # inertia_scale, thrust_scale, motor_lag_scale, sensors
    [weights]                   # nominal, altitude, effort, saturation, activity, crash (>= 0)
    [objective]                 # risk, alpha, blend; min_bandwidth_ratio (handling floor)
    [optimizer]                 # name, learning_rate, clip_norm, iterations, gradient, smoothing,
                                # remat, eval_every, checkpoint_every
    [cmaes]                     # sigma0, popsize
    [vehicle]                   # the vehicle flown (as in simulate configs; default Firefly)
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from hexajax import fault_sets, tunable
from hexajax.config import read_vehicle, vehicle_table
from hexajax.control import KINDS, make
from hexajax.control.features import SPEC_ACCEPTED, check_spec, parse_spec
from hexajax.control.features import canonical as canonical_spec
from hexajax.control.protocol import AttitudeController
from hexajax.errors import ConfigError
from hexajax.fields import SEED_MAX, declared
from hexajax.modes import METHODS, Method
from hexajax.px4.gains import PX4_FREE
from hexajax.schema import (
    POST_FAULT_MIN_S,
    apply_preset,
    read,
    read_gain,
    read_table,
    show,
    turbulence_levels,
    whole_steps,
)
from hexajax.sensors import PRESET_NAMES, Sensors, harsher
from hexajax.userfiles import record_inputs
from hexajax.validity import check_flight
from hexajax.vehicle import VehicleParams
from tuning import envelope as envelopes
from tuning import params
from tuning.cmaes import popsize_field
from tuning.detector import DetectorSearch, applies, remaining
from tuning.ensemble import SPLITS, Flight, SplitSpec
from tuning.minmax import Alternation
from tuning.objective import GRADIENT_MODES, RISKS, CostWeights
from tuning.params import DEFAULT_FREE
from tuning.search import MAX_ITERATIONS, OPTIMIZERS

CONTROLLERS = KINDS  # tdc: the paper's command form; indi: TDC.indi; pid
CERTIFY_MEMBERS = 512  # envelope draws of a tune's own certification (plus the corners)
IDEAL_MEMBERS = 256  # draws on ideal sensing for the report's comparison with the paper's TDC


@dataclasses.dataclass(frozen=True)
class TuneSettings:
    """The top-level values of a tune config (its tables, ``free`` and ``envelope`` are read
    apart)."""

    method: Method = declared("adam", doc="the search (tuning/search.py)", choices=METHODS)
    seed: int = declared(0, 0, SEED_MAX, doc="draws, noise keys and the search's randomness")
    sensors: str = declared(
        "ideal", doc="the training sensors (typical, harsh: an envelope tune)", choices=PRESET_NAMES
    )
    controller: str = declared(
        "tdc", doc="the controller tuned", parse=parse_spec, accepted=SPEC_ACCEPTED
    )
    certify_members: int = declared(
        CERTIFY_MEMBERS, 1, 65536, doc="envelope draws of the tune's own certification"
    )
    ideal_members: int = declared(
        IDEAL_MEMBERS,
        0,
        65536,
        doc="draws of the certification envelope with ideal sensors, flown by the tuned gains "
        "and the paper's TDC (a px4 tune: its starting gains) for the report (at most "
        "certify_members; 0: none; not flown by tune --batch)",
    )


SETTINGS = {f.name for f in dataclasses.fields(TuneSettings)}
TABLES = {"start", "flight", *SPLITS, "weights", "optimizer", "cmaes", "vehicle", "px4"}
TOP_KEYS = SETTINGS | TABLES | {"inputs", "preset", "free", "envelope", "objective"}
TOP_KEYS |= {"adversarial", "detector"}
# A tune may not buy post-fault tracking with a soft fault-free loop: 0.8 lets the optimiser trade
# a fifth of the start's attitude bandwidth (a rise time 25 % longer), no more, before the verdict
# flags it (docs/robust_tuning.md, "Handling qualities"); 0 turns the check off.
MIN_BANDWIDTH_RATIO = 0.8
MAX_MEMBERS = 8192  # per split: one vmapped call holds them all
MAX_POPULATION = 4096


@dataclasses.dataclass(frozen=True)
class OptimizerSettings:
    """``[optimizer]`` of a tune config, declared (hexajax.fields); a preset sets some."""

    name: str = declared("adam", doc="the gradient search's optax optimiser", choices=OPTIMIZERS)
    learning_rate: float = declared(
        0.1, 0.0, 10.0, doc="start of the cosine decay (to a tenth)", lo_open=True
    )
    clip_norm: float = declared(1.0, 0.0, doc="global gradient-norm clip", lo_open=True)
    iterations: int = declared(60, 1, MAX_ITERATIONS, doc="optimiser steps")
    gradient: str = declared(
        "auto", doc="reverse or forward mode (auto: by the free gains)", choices=GRADIENT_MODES
    )
    smoothing: float = declared(
        0.0, 0.0, 0.5, doc="allocator limits smoothed while optimising (0: the real model)"
    )
    remat: bool = declared(True, doc="checkpoint the reverse pass per block (less memory)")
    eval_every: int = declared(5, 1, MAX_ITERATIONS, doc="optimiser steps between validations")
    checkpoint_every: int = declared(10, 1, MAX_ITERATIONS, doc="steps between checkpoints")


_COST = CostWeights()


@dataclasses.dataclass(frozen=True)
class ObjectiveTable:
    """``[objective]``: how member costs become one number (tuning/objective.py), and the
    handling floor of the verdict."""

    risk: str = declared(
        _COST.risk,
        doc="cvar: the mean of the worst alpha share; blend: with the mean; excess: the mean "
        "excess over the cost of bar_deg RMS",
        choices=RISKS,
    )
    alpha: float = declared(
        _COST.alpha, 0.0, 1.0, doc="CVaR level: the worst share of members", lo_open=True
    )
    blend: float = declared(_COST.blend, 0.0, 1.0, doc="share of the mean in blend")
    bar_deg: float = declared(
        _COST.bar_deg,
        0.0,
        45.0,
        doc="excess: post-fault roll and pitch RMS whose tracking cost is the bar [deg]",
        lo_open=True,
    )
    min_bandwidth_ratio: float = declared(
        MIN_BANDWIDTH_RATIO,
        0.0,
        1.0,
        doc="tuned / start fault-free attitude bandwidth below which the verdict flags a "
        "softened loop (0: off)",
    )
    max_overshoot_pct: float = declared(
        0.0,
        0.0,
        100.0,
        "%",
        "fault-free overshoot of the +5° roll and pitch steps above which the verdict flags an "
        "underdamped loop and [weights] overshoot charges the members' median (0: off; an "
        "envelope tune's default: 30.9, damping ratio 0.35)",
    )


# Level 1 damping of an attitude loop: an equivalent damping ratio of at least 0.35 (the
# short-period and mid-term bound of the handling-qualities standards, MIL-F-8785C and
# ADS-33E-PRF); a second-order loop at ζ = 0.35 overshoots a step by exp(−πζ/√(1−ζ²)) = 30.9 %
# (docs/robust_tuning.md, "Handling qualities").
LEVEL1_DAMPING = 0.35
LEVEL1_OVERSHOOT_PCT = round(
    100.0 * math.exp(-math.pi * LEVEL1_DAMPING / math.sqrt(1.0 - LEVEL1_DAMPING**2)), 1
)
# The objective of an envelope tune unless [objective] says otherwise (docs/robust_tuning.md):
# gains to fly are held to Level 1 damping; the paper's problem (ideal sensing, the paper's
# comparison) is not.
ROBUST_OBJECTIVE = ObjectiveTable(
    risk="cvar", alpha=0.2, blend=0.5, max_overshoot_pct=LEVEL1_OVERSHOOT_PCT
)
# 10 deg² s per %² of the members' median beyond the bound: 5 points over costs 250 deg² s per
# axis, of the order of the CVaR of the post-fault tracking costs (docs/robust_tuning.md).
ROBUST_WEIGHTS = CostWeights(overshoot=10.0)


@dataclasses.dataclass(frozen=True)
class CmaesTable:
    """``[cmaes]``: CMA-ES's start (method = "cmaes")."""

    sigma0: float = declared(0.5, 0.0, 5.0, "in z units", "initial step size", lo_open=True)
    popsize: int = popsize_field(MAX_POPULATION, "population (0: CMA-ES's default)")


@dataclasses.dataclass(frozen=True)
class Preset:
    """What a tune preset sets, as instances of the tables a config overrides key by key
    (``hexajax.schema.preset_table``): the flight, the three Cartesian splits, the optimiser."""

    flight: Flight = Flight()
    train: SplitSpec = SplitSpec()
    validation: SplitSpec = SplitSpec()
    test: SplitSpec = SplitSpec()
    optimizer: OptimizerSettings = OptimizerSettings()


def _cartesian(faults, onsets, turbulence, seeds: int = 1, **scales) -> SplitSpec:
    return SplitSpec(
        faults=tuple(faults),
        onsets=tuple(onsets),
        turbulence=turbulence_levels(turbulence, ""),
        seeds=seeds,
        **{k: tuple(v) for k, v in scales.items()},
    )


QUICK = Preset(
    flight=Flight(duration=6.0),
    train=_cartesian(
        ["F1:1", "F1:2", "F1:3", "F2:5:0.5", "F1:1+F1:4"], [1.5, 2.0], ["light", "moderate"]
    ),
    validation=_cartesian(["F1:5", "F2:3:0.25", "F1:2+F1:5"], [1.75], ["light", "moderate"]),
    test=_cartesian(
        ["F1:4", "F1:6", "F2:1:0.4:incipient", "F3:2:-0.15", "F1:3+F1:6"],
        [1.5, 2.25],
        ["light", "moderate", "severe"],
    ),
    optimizer=OptimizerSettings(iterations=120, learning_rate=0.3, eval_every=5),
)
PAPER = Preset(
    flight=Flight(
        duration=8.0,
        shear_w20=5.0,
        gust_amplitude=(3.0, 2.0, 0.0),
        gust_delay=1.0,
        gust_duration=2.0,
    ),
    train=_cartesian(
        fault_sets.single("F1")[:4] + ["F2:5:0.5", "F2:6:0.5:incipient", "F1:1+F1:4", "F1:3+F1:5"],
        [1.5, 2.5],
        ["light", "moderate"],
    ),
    validation=_cartesian(
        ["F1:5", "F2:3:0.25", "F1:2+F1:5"], [2.0], ["light", "moderate"], seeds=2
    ),
    test=_cartesian(
        ["F1:6", "F2:1:0.4:incipient", "F3:2:-0.15", "F4:4", "F1:3+F1:6", "F1:2+F1:4"]
        + ["F1:1+F2:4:0.5"],
        [1.5, 3.0],
        ["light", "moderate", "severe"],
    ),
    optimizer=OptimizerSettings(iterations=120, learning_rate=0.1, eval_every=5),
)
FULL = dataclasses.replace(
    PAPER,
    train=_cartesian(
        fault_sets.single("F1")[:4]
        + ["F2:5:0.5", "F2:6:0.3:incipient", "F3:1:-0.1", "F1:1+F1:4", "F1:3+F1:5", "F1:2+F1:6"],
        [1.5, 2.5],
        ["light", "moderate", "severe"],
        mass_scale=[0.9, 1.1],
        inertia_scale=[0.9, 1.1],
    ),
    optimizer=OptimizerSettings(iterations=120, learning_rate=0.1, eval_every=10),
)
PRESETS = {"quick": QUICK, "paper": PAPER, "full": FULL}


@dataclasses.dataclass(frozen=True)
class TuneConfig:
    preset: str
    method: Method
    seed: int
    free: tuple[str, ...]  # canonical names (tuning.params)
    start: object  # the controller's starting gains (TDCGains or PIDGains)
    flight: Flight
    splits: dict  # split name -> SplitSpec or EnvelopeSplit (the same size and sensors)
    weights: CostWeights
    optimizer: OptimizerSettings
    cmaes_sigma0: float
    cmaes_popsize: int
    raw: dict  # the merged table, for config.json and resume checks
    vehicle: VehicleParams = dataclasses.field(default_factory=VehicleParams.default)
    sensor_start: dict = dataclasses.field(default_factory=dict)  # free sensor gains' start
    kind: str = "tdc"  # CONTROLLERS
    envelope: envelopes.EnvelopeSpec | None = None  # members drawn from it (EnvelopeSplit)
    certify_members: int = CERTIFY_MEMBERS
    ideal_members: int = IDEAL_MEMBERS  # the report's ideal-sensing comparison (evaluation.py)
    adversarial: Alternation = Alternation()  # min–max rounds (tuning/minmax.py); off by default
    detector: DetectorSearch = DetectorSearch()  # the +fdi detector stage (tuning/detector.py)
    # The controller the start gains go into (px4: its airframe); None: the kind's own.
    base: AttitudeController | None = None
    # [objective] min_bandwidth_ratio: the tuned fault-free attitude bandwidth, each axis, at
    # least this share of the start's, else the verdict says the loop was softened (report.py).
    min_bandwidth_ratio: float = MIN_BANDWIDTH_RATIO

    @property
    def controller(self):
        if self.base is None:
            return make(self.kind, self.start)
        return dataclasses.replace(self.base, gains=self.start)


def _split(cfg, name, flight: Flight, n_rotors, sensors, preset: str = "") -> SplitSpec:
    """One Cartesian split; ``preset``: the preset's name where its faults are the preset's
    (not the user's), for the message when they do not fit the vehicle."""
    path = f"{name}."
    t = read_table(cfg, name)
    given_sensors = harsher(sensors) if name == "test" and sensors != "ideal" else (sensors,)
    spec = read(t, SplitSpec, path, base=SplitSpec(sensors=tuple(given_sensors)))
    if "faults" not in t:
        raise ConfigError(f"{path}faults: required, a non-empty list of fault sets")
    for f in spec.faults:
        try:
            fault_sets.parse(f, n_rotors)
        except fault_sets.FaultSpecError as e:
            if preset:
                raise ConfigError(
                    f"{path}faults: the {preset} preset's {f!r} does not fit a vehicle of "
                    f"{n_rotors} rotors ({e}); give [{name}] faults of your own, or an "
                    "[envelope] (tune --envelope FILE)"
                ) from None
            raise ConfigError(f"{path}faults: {e}") from None
    latest = flight.duration - POST_FAULT_MIN_S
    if max(spec.onsets) > latest:
        raise ConfigError(
            f"{path}onsets: at most duration - {POST_FAULT_MIN_S:g} s = {latest:g} s (a verdict "
            f"needs the flight after the fault), got {max(spec.onsets):g}"
        )
    for f in spec.faults:
        last = max(spec.onsets) + flight.fault_spacing * (len(fault_sets.parse(f, n_rotors)) - 1)
        if last >= flight.duration:
            raise ConfigError(
                f"{path}faults: {f!r} starts after the flight ends "
                f"(last onset {last:g} s >= duration {flight.duration:g} s)"
            )
    if spec.size > MAX_MEMBERS:
        raise ConfigError(
            f"{name}: {spec.size:,} members (faults × onsets × turbulence × seeds × "
            f"mass × inertia × sensors); at most {MAX_MEMBERS:,} per "
            "split"
        )
    return spec


def _flight(cfg) -> Flight:
    flight = read(read_table(cfg, "flight"), Flight, "flight.")
    whole_steps(flight.duration, flight.dt, "flight.duration")
    return flight


# B̂⁻¹ / Î of the default start per training sensor preset: the command-form TDC with the
# paper's B̂⁻¹ = Î is unstable with the latency of typical (B·B̂⁻¹ < 0.35) and harsh (< 0.25)
# sensors (stability map, docs/physics.md §8), and a search started there sees only crashes.
STABLE_START = {"ideal": 1.0, "typical": 0.2, "harsh": 0.15}
# The preset's learning rate when the training sensors are not ideal (unless the config sets
# one): the stable range is narrow there, and steps of 0.3 in z jumped across its edge in one
# of five runs of experiments/sensor_tradeoff.py (0.1: none of them).
SENSOR_LEARNING_RATE = 0.1
PID_FREE = ("angle_gain", "rate_gain")  # the PID's default free gains (its D and P terms)
FREE = {"pid": PID_FREE, "px4": PX4_FREE}  # default free gains of a kind (else DEFAULT_FREE)
# Added to a kind's default free gains when the training flies sensors (gains to fly, not the
# paper's three): the gyro low-pass, whose lag is the latency a noisy loop trades against its
# noise, and the command pre-filter τ of the TDC forms (a kind without it skips it). Measured
# on the README's robust command for indi (docs/robust_tuning.md, 2026-12-24): 86.2 % of 608
# certificate members pass with neither, 90.5 % with the cutoff, 91.9 % with both; trained on
# the corners too, 96.5 % and 97.9 % (before the trimmed start; 97.4 % with it).
SENSOR_FREE = ("tau", "sensors.gyro_cutoff_hz")


def _start(cfg, kind, vehicle, train_sensors, free, base, dt) -> tuple[object, dict, dict]:
    """Starting gains: the paper's (for the command-form TDC with B̂⁻¹ scaled into the stable
    range of the training sensors, STABLE_START), sensor gains of the first non-ideal training
    preset, and a free gain whose default lies outside its tuning range moved inside it
    (``tuning.params.inside``); ``[start]`` overrides any declared gain (checked against the
    tuning bounds, not moved). Returns (gains, sensor gains, {canonical name: key as given})."""
    t = read_table(cfg, "start")
    gains = base.gains
    if base.kind == "tdc" and base.form == "tdc":
        scale = min(STABLE_START[s] for s in train_sensors)
        gains = dataclasses.replace(gains, b_hat_inv=np.asarray(gains.b_hat_inv) * scale)
    preset = Sensors.preset(next((s for s in train_sensors if s != "ideal"), "ideal"))
    known = params.catalogue(base)
    given: dict[str, str] = {}
    for key in t:
        try:
            name = params.canonical(base, key)
        except ValueError:
            raise ConfigError(
                f"start: unknown gain {show(key)} for the {kind} controller; "
                f"allowed: {', '.join(known)}"
            ) from None
        if name in given:
            raise ConfigError(f"start: {given[name]!r} and {key!r} name the same gain {name}")
        given[name] = key
    space = params.GainSpace.for_controller(base, vehicle, list(known), dt)
    declared = tunable.declared(gains)
    sensors = {}
    for name in known:
        key = given.get(name)
        if params.is_sensor(name):
            start = float(getattr(preset, name.split(".", 1)[1]))
            if name in free and key is None:
                start = float(params.inside(start, *space.bounds(name)))
            field = name.split(".", 1)[1]
            value = (
                read_gain(t, key, "start.", tunable.declared(preset)[field], 1) if key else start
            )
            sensors[name] = value
            continue
        path = params.gain_path(name)
        default = np.asarray(tunable.get(gains, path), dtype=float)
        if key is not None:  # within the gain's declared valid range (hexajax.tunable)
            value = read_gain(t, key, "start.", declared[path], int(default.size))
        elif name in free:
            value = params.inside(default, *space.bounds(name))
        else:
            continue
        value = np.asarray(value, dtype=float)
        gains = tunable.replace(gains, path, value if default.ndim else float(value))
    return gains, sensors, given


# A px4 tune searches with CMA-ES (100 generations of 10 candidates): the crash terms that
# dominate PX4's tail on rotor failures carry no gradient, and adam moved its CVaR by 1 % in
# 120 steps where CMA-ES moved it by a factor 20 (Typhoon H480 at 100 Hz, docs/px4.md).
PX4_DEFAULTS = {"method": "cmaes", "iterations": 1000, "eval_every": 20}


def _px4_defaults(merged: dict, given: dict, method_given: bool) -> None:
    """PX4_DEFAULTS for what neither the config nor the command line set."""
    if "method" not in given and not method_given:
        merged["method"] = PX4_DEFAULTS["method"]
    user = given.get("optimizer", {}) if isinstance(given.get("optimizer"), dict) else {}
    if merged.get("method") == "cmaes":
        merged["optimizer"] = {
            **read_table(merged, "optimizer"),
            **{k: PX4_DEFAULTS[k] for k in ("iterations", "eval_every") if k not in user},
        }


def _catalogued(controller, names) -> list[str]:
    """The canonical names of those of ``names`` that ``controller`` has."""
    out = []
    for name in names:
        try:
            out.append(params.canonical(controller, name))
        except ValueError:  # not a gain of this kind (the PID has no τ)
            pass
    return out


def _weights(cfg, robust: bool) -> tuple[CostWeights, ObjectiveTable]:
    """[weights] and [objective] (an envelope tune's defaults are ROBUST_WEIGHTS' and
    ROBUST_OBJECTIVE's: the CVaR and the overshoot bound; else the mean, no bound)."""
    weights = read(
        read_table(cfg, "weights"),
        CostWeights,
        "weights.",
        base=ROBUST_WEIGHTS if robust else CostWeights(),
    )
    base = ROBUST_OBJECTIVE if robust else ObjectiveTable()
    o = read(read_table(cfg, "objective"), ObjectiveTable, "objective.", base=base)
    risk = dict(risk=o.risk, alpha=o.alpha, blend=o.blend, bar_deg=o.bar_deg)
    return dataclasses.replace(weights, **risk, max_overshoot_pct=o.max_overshoot_pct), o


def _adversarial(cfg, spec) -> Alternation:
    """[adversarial] (tuning/minmax.py): read from its declarations, then the checks between
    its fields and the envelope."""
    alt = read(read_table(cfg, "adversarial"), Alternation, "adversarial.")
    if alt.members > alt.starts:
        raise ConfigError(
            f"adversarial.members: at most adversarial.starts = {alt.starts} (the "
            f"worst cases come from the starts), got {alt.members}"
        )
    if alt.on and spec is None:
        raise ConfigError(
            "adversarial: the worst cases are searched inside an envelope; declare "
            '[envelope] (or train with sensors = "typical" or "harsh")'
        )
    return alt


def _optimizer(cfg) -> OptimizerSettings:
    return read(read_table(cfg, "optimizer"), OptimizerSettings, "optimizer.")


def build(
    cfg: dict | None = None,
    preset: str | None = None,
    method: str | None = None,
    seed: int | None = None,
    vehicle: VehicleParams | None = None,
    sensors: str | None = None,
    controller: str | None = None,
) -> TuneConfig:
    """A validated TuneConfig: ``preset`` (CLI) or cfg's ``preset`` (default quick), overridden
    by the rest of ``cfg``, then by the CLI's ``method``, ``seed``, ``sensors`` and
    ``controller``."""
    name, merged = apply_preset(cfg, PRESETS, TOP_KEYS, preset)
    if method is not None:
        merged["method"] = method
    if seed is not None:
        merged["seed"] = seed
    if sensors is not None:
        merged["sensors"] = sensors
    if controller is not None:
        merged["controller"] = controller
    merged["preset"] = name
    if vehicle is not None:  # given in Python: recorded, so that config.json resumes it
        merged["vehicle"] = vehicle_table(vehicle)
    vehicle = read_vehicle(merged)
    kind = merged.get("controller", "tdc")
    base_kind, features = check_spec(kind)
    if base_kind == "px4":  # its defaults where the user set none (PX4_DEFAULTS)
        _px4_defaults(merged, cfg or {}, method_given=method is not None)
    top = read({k: v for k, v in merged.items() if k in SETTINGS}, TuneSettings, "")
    method_name = top.method
    kind = canonical_spec(base_kind, features)  # what reports and gains.json name (raw keeps kind)
    base = make(kind, vehicle=vehicle)
    record_inputs(merged)  # before a file is parsed: an edited one is named as changed
    if base_kind == "px4":  # PX4's parameters: [px4] (a .params file, an airframe, values)
        from hexajax.px4 import table

        base = dataclasses.replace(table.read(read_table(merged, "px4")), features=features)
    allowed = ", ".join(params.catalogue(base))
    free = merged.get("free", list(FREE.get(base_kind, DEFAULT_FREE)))
    if not isinstance(free, list) or not free:
        raise ConfigError(f"free: expected a non-empty list of gain names; allowed: {allowed}")
    canonical = []
    for g in free:
        if not isinstance(g, str):
            raise ConfigError(
                f"free: unknown gain {show(g)} for the {kind} controller; allowed: {allowed}"
            )
        try:
            canonical.append(params.canonical(base, g))
        except ValueError as e:
            raise ConfigError(str(e)) from None
    if len(set(canonical)) != len(canonical):
        raise ConfigError(f"free: repeated gain names in {free}")
    free = canonical
    latched = [g for g in free if g.startswith("outer.fdi.")]
    if latched and method_name == "adam":
        raise ConfigError(
            f"free: {', '.join(latched)} has no gradient (the detector's latch), so adam cannot "
            "move it; leave it out of free (the detector stage searches it) or use method = "
            '"cmaes" or "random"'
        )
    flight = _flight(merged)
    sensors = top.sensors
    spec = _envelope(cfg or {}, merged, sensors, flight, vehicle.n_rotors)
    if spec is not None:
        envelopes.check_controllable(spec.envelope, vehicle)  # the tune certifies over it
        merged["envelope"] = spec.as_table()  # resolved: config.json resumes the same members
    if spec is None:
        user = cfg or {}
        splits: dict[str, SplitSpec | EnvelopeSplit] = {
            s: _split(
                merged,
                s,
                flight,
                vehicle.n_rotors,
                sensors,
                "" if "faults" in read_table(user, s) else name,
            )
            for s in SPLITS
        }
    else:
        splits = {s: EnvelopeSplit(spec, s) for s in SPLITS}
        for s, split in splits.items():
            if split.size > MAX_MEMBERS:
                raise ConfigError(
                    f"envelope.{s}: {split.size:,} members with the corners; at "
                    f"most {MAX_MEMBERS:,} per split"
                )
    px4_file = read_table(merged, "px4").get("params")
    check_flight(
        vehicle,
        flight.dt,
        {f"{s}.sensors: {n} (its gyro_cutoff_hz)": n for s in SPLITS for n in splits[s].sensors},
        "flight.",
        controllers=[base],
        source=f"px4.params: {px4_file}: " if px4_file else "px4.",
    )
    cm = read(read_table(merged, "cmaes"), CmaesTable, "cmaes.")
    noisy = any(s != "ideal" for s in splits["train"].sensors)
    if "free" not in merged and noisy and base_kind != "px4":  # PX4 tunes its own IMU filters
        free += [g for g in _catalogued(base, SENSOR_FREE) if g not in free]
        merged["free"] = list(free)  # recorded: config.json names what was tuned
    sensor_free = [n for n in free if params.is_sensor(n)]
    if sensor_free and not any(s != "ideal" for s in splits["train"].sensors):
        raise ConfigError(
            f"free: {', '.join(sensor_free)} tune the sensor model, which ideal "
            'sensing does not fly; train with sensors = "typical" or '
            '"harsh"'
        )
    user_optimizer = (cfg or {}).get("optimizer", {})
    if noisy and isinstance(user_optimizer, dict) and "learning_rate" not in user_optimizer:
        merged["optimizer"] = {
            **read_table(merged, "optimizer"),
            "learning_rate": SENSOR_LEARNING_RATE,
        }
    _say_clamped(base, free, flight.dt)
    start, sensor_start, given = _start(
        merged, kind, vehicle, splits["train"].sensors, free, base, flight.dt
    )
    detector = read(read_table(merged, "detector"), DetectorSearch, "detector.")
    if "detector" in (cfg or {}) and not features.fdi:
        raise ConfigError(
            f'detector: tunes the fault detector of a "+fdi" controller; controller = "{kind}" '
            f'has none (fly "{kind}+fdi", or remove [detector])'
        )
    started = dataclasses.replace(base, gains=start)
    _check_start_inside_bounds(started, sensor_start, free, vehicle, given, flight.dt)
    if applies(started, free, detector):
        try:
            _check_start_inside_bounds(started, {}, remaining(free), vehicle, given, flight.dt)
        except ConfigError as e:
            raise ConfigError(
                f"{e}: the detector stage searches it from there ([detector] generations = 0 "
                "flies it as given)"
            ) from None
    weights, objective = _weights(merged, spec is not None)
    _say_overshoot_unread(weights, splits["train"], flight)
    if spec is not None:  # resolved: a run checkpointed under other defaults is another config
        merged["weights"] = read_table(merged, "weights") | {"overshoot": weights.overshoot}
        bound = {"max_overshoot_pct": objective.max_overshoot_pct}
        merged["objective"] = read_table(merged, "objective") | bound
    built = TuneConfig(
        preset=name,
        method=method_name,
        seed=top.seed,
        free=tuple(free),
        start=start,
        flight=flight,
        splits=splits,
        weights=weights,
        optimizer=_optimizer(merged),
        cmaes_sigma0=cm.sigma0,
        cmaes_popsize=cm.popsize,
        raw=merged,
        vehicle=vehicle,
        sensor_start={n: v for n, v in sensor_start.items() if n in free},
        kind=kind,
        envelope=spec,
        certify_members=top.certify_members,
        ideal_members=min(top.ideal_members, top.certify_members),
        adversarial=_adversarial(merged, spec),
        detector=detector,
        base=base,
        min_bandwidth_ratio=objective.min_bandwidth_ratio,
    )
    check_memory(built)
    return built


def _envelope(user: dict, merged: dict, sensors: str, flight: Flight, n_rotors: int):
    """The tune's envelope (None: Cartesian splits). ``[envelope]`` declares one; a noise-aware
    tune (sensors typical or harsh) without its own split tables uses the default envelope
    (tuning/envelope.py) with the training sensors and everything harsher; ``envelope = false``
    keeps the preset's splits."""
    value = merged.get("envelope")
    if value is False:
        return None
    if value is None:
        if sensors == "ideal" or any(s in user for s in SPLITS):
            return None
        value = {"sensors": list(harsher(sensors))}
    if not isinstance(value, dict):
        raise ConfigError(f"envelope: expected a table or false, got {show(value)}")
    return envelopes.read(value, flight.duration, n_rotors, flight.fault_spacing)


@dataclasses.dataclass(frozen=True)
class EnvelopeSplit:
    """A split drawn from an envelope: its size and sensor presets as a SplitSpec has them."""

    spec: envelopes.EnvelopeSpec
    name: str

    @property
    def size(self) -> int:
        corners = (
            len(envelopes.corners(self.spec.envelope)) if (self.spec.with_corners(self.name)) else 0
        )
        return self.spec.count(self.name) + corners

    @property
    def sensors(self) -> tuple[str, ...]:
        return self.spec.envelope.sensors


# Memory per training member, measured (experiments/PERF_NOTES.md: reverse pass of 1,024
# members × 5,000 steps, 12.9 GiB stored per step without checkpointing, 0.27 GiB with 100-step
# blocks), rounded up.
RESIDUAL_BYTES = 3 * 1024  # per member-step the reverse pass stores
CARRY_BYTES = 1024  # per member and checkpointed block boundary
EVAL_BYTES = 16 * 1024  # per member of a forward evaluation (population × members at once)


def gradient_bytes(steps: int, remat: bool = True) -> int:
    """Memory [bytes] the reverse pass of one member's flight of ``steps`` steps stores (with
    ``remat``: the carry at each block boundary and one block's residuals)."""
    from hexajax.rollout import NOISE_BLOCK

    blocks = -(-steps // NOISE_BLOCK)
    return blocks * CARRY_BYTES + NOISE_BLOCK * RESIDUAL_BYTES if remat else steps * RESIDUAL_BYTES


def check_memory(cfg: TuneConfig, variants: int = 1) -> None:
    """Refuse a job whose training step would not fit in memory (``variants``: a batch job)."""
    from hexajax import memory
    from tuning.cmaes import CMAES

    steps = round(cfg.flight.duration / cfg.flight.dt)
    n = cfg.splits["train"].size
    if cfg.method == "adam":
        per_member = gradient_bytes(steps, cfg.optimizer.remat)
        what = f"gradients of {n:,} members × {steps:,} steps"
    else:
        size = params.GainSpace.for_controller(cfg.controller, cfg.vehicle, cfg.free).size
        pop = CMAES(n=size, popsize=cfg.cmaes_popsize).lam
        n, per_member = n * pop, EVAL_BYTES
        what = f"populations of {pop} × {n // pop:,} members"
    if variants > 1:
        what += f" for {variants} variants"
    memory.require(variants * n * per_member, what, "train")


def _say_clamped(controller, free, dt) -> None:
    """One warning per free filter cutoff whose tuning range the flight's dt cuts."""
    import warnings

    try:
        cut = params.clamped(controller, dt)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    for name in free:
        if name in cut:
            rng, edge = cut[name]
            warnings.warn(
                f"free: {name} is tuned in [{rng.lo:g}, {edge:g}] {rng.unit}, not "
                f"[{rng.lo:g}, {rng.hi:g}]: the dt = {dt:g} s loop runs no higher "
                "cutoff",
                stacklevel=2,
            )


def _say_overshoot_unread(weights: CostWeights, train, flight: Flight) -> None:
    """One warning when the cost's overshoot term reads training members whose first fault
    comes before the roll step has peaked or after the pitch reversal (the term reads each
    member's overshoot before its fault: hexajax.scenario.overshoot_readable); their overshoot
    then reads short (0 at an onset at or before the 1 s step) or doubled, and the term with it."""
    import warnings

    from hexajax.scenario import PITCH_REVERSAL, ROLL_STEP_S, STEP_PEAK_S, overshoot_readable

    if not (weights.overshoot and weights.max_overshoot_pct):  # a tune flies the steps
        return
    envelope = getattr(train, "spec", None)
    onsets = envelope.envelope.onset_s if envelope is not None else train.onsets
    if overshoot_readable([min(onsets), max(onsets)], flight.duration).all():
        return
    lo, hi = ROLL_STEP_S + STEP_PEAK_S, PITCH_REVERSAL * flight.duration
    window = (
        f"from onsets of {lo:g} to {hi:g} s"
        if lo <= hi
        else f"from none in a {flight.duration:g} s flight (at least {lo / PITCH_REVERSAL:.3g} s)"
    )
    warnings.warn(
        f"objective.max_overshoot_pct: the training faults start at {min(onsets):g}–"
        f"{max(onsets):g} s, and the cost reads a member's fault-free overshoot {window}: "
        "after the roll step's peak, before the pitch reversal; the bound acts on a misread "
        "overshoot (the verdict's handling flight still judges it)",
        stacklevel=2,
    )


def _check_start_inside_bounds(controller, sensor_start: dict, free, vehicle, given: dict, dt):
    space = params.GainSpace.for_controller(controller, vehicle, free, dt)
    for n in free:
        lo, hi = space.bounds(n)
        value = (
            sensor_start[n]
            if params.is_sensor(n)
            else tunable.get(controller.gains, params.gain_path(n))
        )
        g = np.atleast_1d(np.asarray(value, dtype=float))
        if np.any(g <= lo) or np.any(g >= hi):
            raise ConfigError(
                f"start.{given.get(n, n)}: {g.tolist()} must lie inside the tuning bounds "
                f"({', '.join(f'{a:.4g}' for a in lo)}) .. ({', '.join(f'{b:.4g}' for b in hi)})"
            )


def total_members(cfg: TuneConfig) -> dict:
    return {s: spec.size for s, spec in cfg.splits.items()}
