"""TOML configs for ``hexajax simulate``: validated in Python before anything is compiled.

Every error is a ``ConfigError`` with one line naming the key and the allowed values. A config
starts from the paper's §4 flight and overrides what it names (see ``examples/paper.toml``).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from typing import Any

import numpy as np

from hexajax.control import PID, TDC, OuterGains, PIDGains, TDCGains
from hexajax.control.tdc import DELAYED_INPUTS
from hexajax.dynamics import initial_state
from hexajax.errors import ConfigError
from hexajax.faults import ABRUPT, Faults
from hexajax.integrators import INTEGRATORS
from hexajax.layout import LAYOUTS
from hexajax.scenario import CommandSchedule, Scenario
from hexajax.userfiles import load_toml
from hexajax.vehicle import VehicleParams
from hexajax.wind import TURBULENCE_W20, Wind

CONTROLLERS = ("tdc", "pid")
POST_FAULT_MIN_S = 1.0  # [s] flown after the last fault, for any verdict on it (tune, sweep)
SEED_MAX = 2**31 - 1  # PRNG seeds and counts of seeds: what every platform's int32 holds


@dataclasses.dataclass(frozen=True)
class SimulationConfig:
    vehicle: VehicleParams
    controller: Any
    scenario: Scenario
    seed: int
    integrator: str
    decimation: int


# --- small typed readers -------------------------------------------------------------------


def _number(table, key, path, default, lo=-math.inf, hi=math.inf, lo_open=False):
    value = table.get(key, default)
    name = f"{path}{key}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{name}: expected a number, got {_show(value)}")
    try:
        value = float(value)
    except OverflowError:
        raise ConfigError(f"{name}: {_show(value)} is too large") from None
    too_low = value <= lo if lo_open else value < lo
    if not math.isfinite(value) or too_low or value > hi:
        bound = f"> {lo}" if lo_open else f">= {lo}"
        allowed = f"{bound}" + (f" and <= {hi}" if math.isfinite(hi) else "")
        raise ConfigError(f"{name}: must be {allowed}, got {_show(value)}")
    return value


def _show(value, limit: int = 40) -> str:
    """repr of a user's value, cut to one short line (a 400-digit number stays readable)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _numbers(table, key, path, default, length, lo=-math.inf, hi=math.inf):
    value = table.get(key, default)
    name = f"{path}{key}"
    if not isinstance(value, (list, tuple)) or len(value) != length:
        raise ConfigError(f"{name}: expected a list of {length} numbers, got {_show(value)}")
    return np.array([_number({key: v}, key, path, None, lo, hi) for v in value])


def number_list(table, key, path, default, lo=-math.inf, hi=math.inf, min_length=1,
                max_length=10_000):  # fmt: skip
    """A list of ``min_length``..``max_length`` numbers in [lo, hi], as a float array."""
    value = table.get(key, default)
    name = f"{path}{key}"
    if not isinstance(value, (list, tuple)) or not min_length <= len(value) <= max_length:
        raise ConfigError(f"{name}: expected a list of {min_length} to {max_length} numbers, "
                          f"got {_show(value)}")  # fmt: skip
    return np.array([_number({key: v}, key, path, None, lo, hi) for v in value])


def _list(table, key, path, default, what="", max_length=10_000):
    """A non-empty list (``what``: what its entries are, for the message)."""
    value = table.get(key, default)
    if not isinstance(value, list) or not value:
        raise ConfigError(f"{path}{key}: expected a non-empty list{what}, got {_show(value)}")
    if len(value) > max_length:
        raise ConfigError(f"{path}{key}: at most {max_length} entries, got {len(value)}")
    return value


def _integer(table, key, path, default, lo, hi=SEED_MAX):
    value = table.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ConfigError(f"{path}{key}: must be an integer from {lo} to {hi}, "
                          f"got {_show(value)}")  # fmt: skip
    return value


def _string(table, key, path, default, what):
    value = table.get(key, default)
    if not isinstance(value, str):
        raise ConfigError(f"{path}{key}: expected {what} (a string), got {_show(value)}")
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


def apply_preset(cfg: dict, presets: dict, top_keys, preset: str | None = None):
    """(preset name, ``presets[name]`` with the rest of ``cfg`` laid over it): the name is the
    ``preset`` argument (a CLI option), else cfg's ``preset``, else the first preset."""
    cfg = dict(cfg or {})
    _check_keys(cfg, top_keys, "")
    name = preset or _choice(cfg, "preset", "", next(iter(presets)), tuple(presets))
    return name, merge_tables(presets[name], {k: v for k, v in cfg.items() if k != "preset"})


TURBULENCE_LEVELS = {"calm": 0.0, **TURBULENCE_W20}
TURBULENCE_ALIASES = {"off": "calm"}  # the word the first simulate configs used
TURBULENCE_MAX = 50.0  # [m/s] W20; "severe" is 23 m/s


def turbulence_level(v, path) -> float:
    """Dryden W20 [m/s] of a level name (calm, light, moderate, severe) or a number."""
    if isinstance(v, str):
        name = TURBULENCE_ALIASES.get(v, v)
        if name not in TURBULENCE_LEVELS:
            raise ConfigError(f"{path}turbulence: unknown {_show(v)}; allowed: "
                              f"{', '.join(TURBULENCE_LEVELS)} or W20 in m/s")  # fmt: skip
        return TURBULENCE_LEVELS[name]
    return _number({"turbulence": v}, "turbulence", path, None, 0.0, TURBULENCE_MAX)


def turbulence_levels(values, path) -> tuple:
    return tuple(turbulence_level(v, path) for v in values)


def _choice(table, key, path, default, allowed):
    value = table.get(key, default)
    if not isinstance(value, str) or value not in allowed:
        raise ConfigError(f"{path}{key}: unknown {_show(value)}; allowed: {', '.join(allowed)}")
    return value


def _table(config, key, path=""):
    value = config.get(key, {})
    if not isinstance(value, dict):
        raise ConfigError(f"{path}{key}: expected a table, got {_show(value)}")
    return value


def _check_keys(table, allowed, path):
    for key in table:
        if key not in allowed:
            where = path.rstrip(".") or "config"
            raise ConfigError(
                f"{where}: unknown key {_show(key)}; allowed: {', '.join(sorted(allowed))}"
            )


# --- sections --------------------------------------------------------------------------------

VEHICLE_SCALARS = (
    "mass", "arm_length", "rotor_hub_height", "thrust_coeff", "moment_coeff", "rotor_inertia",
    "motor_bandwidth", "rotor_speed_min", "rotor_speed_max", "gravity", "rotor_drag_coeff",
    "rolling_moment_coeff", "body_drag_coeff", "body_area", "air_density",
)  # fmt: skip
# Physical bounds: within a factor of VEHICLE_RANGE of the default vehicle (a 15 g to 150 kg
# multirotor), except where physics gives a narrower range. Values outside are typing errors
# (gravity 1e30) that would otherwise fly as a frozen, "successful" flight.
VEHICLE_RANGE = 100.0
VEHICLE_BOUNDS = {"gravity": (0.1, 100.0), "air_density": (0.01, 10.0),
                  "rotor_hub_height": (-1.0, 1.0)}  # fmt: skip
ZERO_ALLOWED = ("rotor_speed_min", "rotor_drag_coeff", "rolling_moment_coeff", "body_drag_coeff")


def _vehicle_bounds(key) -> tuple[float, float]:
    if key in VEHICLE_BOUNDS:
        return VEHICLE_BOUNDS[key]
    default = getattr(VehicleParams, key)
    hi = max(default, 1e-6) * VEHICLE_RANGE
    if key == "rotor_speed_min":
        hi = VehicleParams.rotor_speed_max * VEHICLE_RANGE
    return (0.0 if key in ZERO_ALLOWED else default / VEHICLE_RANGE), hi


def _vehicle(cfg) -> VehicleParams:
    t = _table(cfg, "vehicle")
    _check_keys(t, set(VEHICLE_SCALARS) | {"layout", "inertia", "drag"}, "vehicle.")
    v = VehicleParams.default(_choice(t, "layout", "vehicle.", "PNPNPN", tuple(LAYOUTS)))
    changes = {}
    for key in VEHICLE_SCALARS:
        if key in t:
            lo, hi = _vehicle_bounds(key)
            changes[key] = _number(t, key, "vehicle.", None, lo, hi)
    if "inertia" in t:
        default = np.asarray(v.inertia)
        lo, hi = float(default.min()) / VEHICLE_RANGE, float(default.max()) * VEHICLE_RANGE
        changes["inertia"] = _numbers(t, "inertia", "vehicle.", None, 3, lo, hi)
    v = v.replace(**changes)
    if v.rotor_speed_min >= v.rotor_speed_max:
        raise ConfigError("vehicle.rotor_speed_min: must be below vehicle.rotor_speed_max")
    if t.get("drag", True) is False:
        v = v.without_drag()
    return v


GAIN_MAX = 1000.0  # any PID or outer-loop gain; a typing error beyond this, not a design


def _outer(t, path) -> OuterGains:
    o = OuterGains()
    return OuterGains(**{f.name: _number(t, f.name, path, getattr(o, f.name), 0.0, GAIN_MAX)
                         for f in dataclasses.fields(OuterGains)})  # fmt: skip


def _controller(cfg, kind, vehicle):
    outer_keys = {f.name for f in dataclasses.fields(OuterGains)}
    if kind == "tdc":
        t = _table(cfg, "tdc")
        p = TDCGains.paper(vehicle)
        gain_keys = {"omega_n", "zeta", "b_hat_inv", "tau", "accel_filter_bandwidth"}
        _check_keys(t, gain_keys | outer_keys | {"accel_filter", "delayed_input"}, "tdc.")
        gains = TDCGains(
            omega_n=_numbers(t, "omega_n", "tdc.", list(p.omega_n), 2, 1e-6, 300.0),
            zeta=_numbers(t, "zeta", "tdc.", list(p.zeta), 2, 1e-6, 50.0),
            b_hat_inv=_numbers(t, "b_hat_inv", "tdc.", list(p.b_hat_inv), 2, 1e-9, 10.0),
            tau=_numbers(t, "tau", "tdc.", list(p.tau), 2, 1e-6, 1000.0),
            accel_filter_bandwidth=_number(
                t, "accel_filter_bandwidth", "tdc.", 40.0, 0.0, 1000.0, lo_open=True
            ),  # fmt: skip
            outer=_outer(t, "tdc."),
        )
        accel_filter = t.get("accel_filter", False)
        if not isinstance(accel_filter, bool):
            raise ConfigError(f"tdc.accel_filter: expected true or false, got {accel_filter!r}")
        delayed = _choice(t, "delayed_input", "tdc.", "command", DELAYED_INPUTS)
        return TDC(gains, accel_filter=accel_filter, delayed_input=delayed)
    t = _table(cfg, "pid")
    p = PIDGains.paper(vehicle)
    _check_keys(t, {"angle_gain", "rate_gain", "integral_gain"} | outer_keys, "pid.")
    return PID(
        PIDGains(
            angle_gain=_numbers(t, "angle_gain", "pid.", list(p.angle_gain), 2, 0.0, GAIN_MAX),
            rate_gain=_numbers(t, "rate_gain", "pid.", list(p.rate_gain), 2, 0.0, GAIN_MAX),
            integral_gain=_numbers(
                t, "integral_gain", "pid.", list(p.integral_gain), 2, 0.0, GAIN_MAX
            ),  # fmt: skip
            outer=_outer(t, "pid."),
        )
    )


def _faults(cfg, duration, n_rotors) -> Faults:
    if "faults" not in cfg:
        return Faults.paper()
    entries = cfg["faults"]
    if not isinstance(entries, list):
        raise ConfigError("faults: expected an array of tables ([[faults]])")
    out = []
    for i, e in enumerate(entries):
        path = f"faults[{i}]."
        if not isinstance(e, dict):
            raise ConfigError(f"faults[{i}]: expected a table")
        _check_keys(e, {"motor", "onset", "alpha", "rate", "offset", "reversed"}, path)
        motor = e.get("motor")
        if isinstance(motor, bool) or not isinstance(motor, int) or not 1 <= motor <= n_rotors:
            raise ConfigError(f"{path}motor: must be an integer 1..{n_rotors}, got {motor!r}")
        rate = e.get("rate", "abrupt")
        rate = ABRUPT if rate == "abrupt" else _number(e, "rate", path, None, 0.0, lo_open=True)
        reversed_ = e.get("reversed", False)
        if not isinstance(reversed_, bool):
            raise ConfigError(f"{path}reversed: expected true or false, got {reversed_!r}")
        out.append(
            dict(
                motor=motor,
                onset=_number(e, "onset", path, 0.0, 0.0, duration),
                alpha=_number(e, "alpha", path, 0.0, 0.0, 1.0),
                rate=rate,
                offset=_number(e, "offset", path, 0.0, -1.0, 0.0),
                reversed=reversed_,
            )
        )
    return Faults.make(out) if out else Faults.none()


SHEAR_MAX = 30.0  # [m/s] mean wind at 20 ft (a gale)
GUST_MAX = 20.0  # [m/s] per component


def _wind(cfg) -> Wind:
    if "wind" not in cfg:
        return Wind.paper()
    t = _table(cfg, "wind")
    _check_keys(t, {"shear_w20", "shear_z0_ft", "direction_deg", "gust_amplitude", "gust_onset",
                    "gust_duration", "turbulence", "airspeed_floor"}, "wind.")  # fmt: skip
    return Wind(
        shear_w20=_number(t, "shear_w20", "wind.", 0.0, 0.0, SHEAR_MAX),
        shear_z0_ft=_number(t, "shear_z0_ft", "wind.", 0.15, 0.0, 10.0, lo_open=True),
        direction=math.radians(_number(t, "direction_deg", "wind.", 0.0, -360.0, 360.0)),
        gust_amplitude=_numbers(
            t, "gust_amplitude", "wind.", [0.0, 0.0, 0.0], 3, -GUST_MAX, GUST_MAX
        ),  # fmt: skip
        gust_onset=_number(t, "gust_onset", "wind.", 1e9, 0.0, 1e9),
        gust_duration=_number(t, "gust_duration", "wind.", 1.0, 0.0, 3600.0, lo_open=True),
        turbulence_w20=turbulence_level(t.get("turbulence", "calm"), "wind."),
        airspeed_floor=_number(t, "airspeed_floor", "wind.", 1.0, 0.0, 10.0, lo_open=True),
    )


def _commands(cfg, duration) -> CommandSchedule:
    if "commands" not in cfg:
        return Scenario.paper(duration=duration).commands
    t = _table(cfg, "commands")
    _check_keys(t, {"times", "altitude", "roll_deg", "pitch_deg", "yaw_deg"}, "commands.")
    times = number_list(t, "times", "commands.", None, 0.0, duration)
    k = len(times)
    if times[0] != 0.0 or np.any(np.diff(times) <= 0):
        raise ConfigError("commands.times: must start at 0 and increase strictly")
    columns = [
        _numbers(t, "altitude", "commands.", [10.0] * k, k, 0.0, ALTITUDE_MAX),
        np.radians(_numbers(t, "roll_deg", "commands.", [0.0] * k, k, -45.0, 45.0)),
        np.radians(_numbers(t, "pitch_deg", "commands.", [0.0] * k, k, -45.0, 45.0)),
        np.radians(_numbers(t, "yaw_deg", "commands.", [0.0] * k, k, -360.0, 360.0)),
    ]
    return CommandSchedule(times, np.stack(columns, axis=1))


ALTITUDE_MAX = 1000.0  # [m] start and commanded altitude (the wind models are for low level)


def _initial(cfg, vehicle):
    t = _table(cfg, "initial")
    _check_keys(t, {"position", "velocity", "euler_deg", "body_rates"}, "initial.")
    position = _numbers(t, "position", "initial.", [0.0, 0.0, 0.0], 3, -1e4, 1e4)
    if not 0.0 <= position[2] <= ALTITUDE_MAX:
        raise ConfigError(f"initial.position: altitude must be >= 0 and <= {ALTITUDE_MAX:g} m, "
                          f"got {position[2]:g}")  # fmt: skip
    return initial_state(
        vehicle,
        position=position,
        velocity=_numbers(t, "velocity", "initial.", [0.0, 0.0, 0.0], 3, -50.0, 50.0),
        euler=np.radians(_numbers(t, "euler_deg", "initial.", [0.0, 0.0, 0.0], 3, -80.0, 80.0)),
        body_rates=_numbers(t, "body_rates", "initial.", [0.0, 0.0, 0.0], 3, -50.0, 50.0),
    )


TOP_KEYS = {
    "duration", "dt", "controller", "integrator", "seed", "decimation", "windows", "vehicle",
    "tdc", "pid", "commands", "faults", "wind", "initial",
}  # fmt: skip


def build(cfg: dict, controller: str | None = None, duration: float | None = None):
    """A validated SimulationConfig from a parsed TOML table (CLI options override it)."""
    _check_keys(cfg, TOP_KEYS, "")
    dur = duration if duration is not None else cfg.get("duration", 50.0)
    dur = _number({"duration": dur}, "duration", "", None, 0.0, 3600.0, lo_open=True)
    dt = _number(cfg, "dt", "", 0.01, 1e-4, 0.05)
    if abs(dur / dt - round(dur / dt)) > 1e-6:
        raise ConfigError(f"duration: must be a whole number of steps of dt = {dt}, got {dur}")
    kind = controller or _choice(cfg, "controller", "", "tdc", CONTROLLERS)
    if kind not in CONTROLLERS:
        raise ConfigError(f"controller: unknown {kind!r}; allowed: {', '.join(CONTROLLERS)}")
    vehicle = _vehicle(cfg)
    paper_edges = [6.0, 10.0, 20.0, 30.0]
    default = [e for e in paper_edges if e < dur] + [dur] if dur > 6 else [0.0, dur]
    edges = number_list(cfg, "windows", "", default, 0.0, dur, min_length=2, max_length=64)
    if np.any(np.diff(edges) <= 0):
        raise ConfigError("windows: need at least two strictly increasing times within the flight")
    faults = _faults(cfg, dur, vehicle.n_rotors)
    scenario = Scenario(
        commands=_commands(cfg, dur),
        faults=faults,
        wind=_wind(cfg),
        initial=_initial(cfg, vehicle),
        window_edges=edges,
        duration=dur,
        dt=dt,
    )
    seed = _integer(cfg, "seed", "", 0, 0)
    decimation = _integer(cfg, "decimation", "", 1, 1, scenario.n_steps)
    return SimulationConfig(
        vehicle=vehicle,
        controller=_controller(cfg, kind, vehicle),
        scenario=scenario,
        seed=seed,
        integrator=_choice(cfg, "integrator", "", "rk4", INTEGRATORS),
        decimation=decimation,
    )


def load(path) -> dict:
    """Parse a TOML file; every problem with it is a one-line ConfigError naming it."""
    return load_toml(path, "--config")
