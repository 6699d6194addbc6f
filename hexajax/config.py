"""TOML configs for ``hexajax simulate``: validated in Python before anything is compiled.

Every error is a ``ConfigError`` with one line naming the key and the allowed values. A config
starts from the paper's §4 flight and overrides what it names (see ``examples/paper.toml``).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from hexajax import tunable
from hexajax.control import KINDS, PID, TDC, PIDGains, TDCGains
from hexajax.control.features import check_spec
from hexajax.control.tdc import DELAYED_INPUTS
from hexajax.dynamics import initial_state
from hexajax.errors import ConfigError
from hexajax.faults import ABRUPT, Faults
from hexajax.layout import LAYOUTS, custom_layout
from hexajax.modes import GYRO_FILTERS, INTEGRATORS
from hexajax.scenario import CommandSchedule, Scenario, default_windows
from hexajax.schema import (
    GUST_MAX,
    SHEAR_MAX,
    check_keys,
    read_choice,
    read_gain,
    read_integer,
    read_number,
    read_number_list,
    read_numbers,
    read_table,
    show,
    turbulence_level,
    whole_steps,
)
from hexajax.userfiles import load_config
from hexajax.validity import (  # noqa: F401 (check_resolved, MOTOR_LAG_STEP_MAX: re-exported)
    MOTOR_LAG_STEP_MAX,
    check_flight,
    check_resolved,
    check_vehicle,
)
from hexajax.vehicle import VehicleParams
from hexajax.wind import Wind

CONTROLLERS = KINDS  # hexajax.control; indi reads the [tdc] table
PAPER_NOMINAL_START = 6.0  # [s] end of the paper flight's climb and attitude steps


@dataclasses.dataclass(frozen=True)
class SimulationConfig:
    vehicle: VehicleParams
    controller: Any
    scenario: Scenario
    seed: int
    integrator: str
    decimation: int
    realisation: int | None = None  # noise key fold_in(PRNGKey(seed), realisation) if given

    def key(self):
        """The flight's noise key (turbulence and sensor noise)."""
        import jax

        base = jax.random.PRNGKey(self.seed)
        return base if self.realisation is None else jax.random.fold_in(base, self.realisation)


# --- small typed readers -------------------------------------------------------------------


# --- sections --------------------------------------------------------------------------------

VEHICLE_SCALARS = (
    "mass",
    "arm_length",
    "rotor_hub_height",
    "thrust_coeff",
    "moment_coeff",
    "rotor_inertia",
    "motor_bandwidth",
    "rotor_speed_min",
    "rotor_speed_max",
    "gravity",
    "rotor_drag_coeff",
    "rolling_moment_coeff",
    "body_drag_coeff",
    "body_area",
    "air_density",
    "thrust_coeff_linear",
    "moment_coeff_linear",
    "inflow_drag_coeff",
    "motor_spin_down_ratio",
    "motor_quadratic_up",
    "motor_quadratic_down",
)
# Physical bounds: within a factor of VEHICLE_RANGE of the default vehicle (a 15 g to 150 kg
# multirotor), except where physics gives a narrower range. Values outside are typing errors
# (gravity 1e30) that would otherwise fly as a frozen, "successful" flight.
VEHICLE_RANGE = 100.0
VEHICLE_BOUNDS = {
    "gravity": (0.1, 100.0),
    "air_density": (0.01, 10.0),
    "rotor_hub_height": (-1.0, 1.0),
    # The optional terms are off (0, or ratio 1) by default: ranges of their own.
    "thrust_coeff_linear": (-1.0, 1.0),
    "moment_coeff_linear": (-0.1, 0.1),
    "inflow_drag_coeff": (0.0, 0.01),
    "motor_spin_down_ratio": (0.0, 100.0),
    "motor_quadratic_up": (0.0, 1.0),
    "motor_quadratic_down": (0.0, 1.0),
    # Rotor constants and inertias scale with size faster than the mass: a 27 g
    # Crazyflie has b ≈ 2e-8 N s² and I ≈ 1.5e-5 kg m², beyond a factor of 100.
    "thrust_coeff": (1e-10, 1e-3),
    "moment_coeff": (1e-13, 1e-4),
    "rotor_inertia": (1e-11, 0.1),
}
INERTIA_MIN = 1e-7  # [kg m²] a 10 g vehicle's
ZERO_ALLOWED = ("rotor_speed_min", "rotor_drag_coeff", "rolling_moment_coeff", "body_drag_coeff")


def _vehicle_bounds(key) -> tuple[float, float]:
    if key in VEHICLE_BOUNDS:
        return VEHICLE_BOUNDS[key]
    default = getattr(VehicleParams, key)
    hi = max(default, 1e-6) * VEHICLE_RANGE
    if key == "rotor_speed_min":
        hi = VehicleParams.rotor_speed_max * VEHICLE_RANGE
    lo = 0.0 if key in ZERO_ALLOWED else default / VEHICLE_RANGE
    return float(f"{lo:.6g}"), float(f"{hi:.6g}")  # 1.53 / 100 is 0.0153, not ...0001


VEHICLE_KEYS = set(VEHICLE_SCALARS) | {
    "layout",
    "inertia",
    "drag",
    "arm_angles_deg",
    "spin_signs",
    "preset",
}
VEHICLE_PRESETS = ("firefly", "typhoon_h480")  # the default vehicle; PX4 SITL's hexacopter
MAX_ROTORS = 12


def read_vehicle(cfg, derived: bool = True) -> VehicleParams:
    """The ``[vehicle]`` table of any config (simulate, tune, sweep, reproduce, acai): the default
    vehicle on ``layout`` (or on ``arm_angles_deg`` + ``spin_signs``, 4 to 12 rotors), with the
    quantities it names replaced. ``derived``: check the derived quantities too
    (``validity.check_vehicle``; off only for a table still to be completed)."""
    t = read_table(cfg, "vehicle")
    check_keys(t, VEHICLE_KEYS, "vehicle.")
    v = VehicleParams.default(read_choice(t, "layout", "vehicle.", "PNPNPN", tuple(LAYOUTS)))
    if read_choice(t, "preset", "vehicle.", "firefly", VEHICLE_PRESETS) == "typhoon_h480":
        if "layout" in t:
            raise ConfigError("vehicle.layout: the typhoon_h480 preset has its own layout")
        from hexajax.px4.typhoon import typhoon_h480

        v = typhoon_h480()
    changes = {}
    if "arm_angles_deg" in t or "spin_signs" in t:
        if "layout" in t:
            raise ConfigError("vehicle.layout: give either layout or arm_angles_deg + spin_signs")
        angles = read_number_list(
            t, "arm_angles_deg", "vehicle.", None, -360.0, 360.0, 4, MAX_ROTORS
        )
        signs = read_numbers(t, "spin_signs", "vehicle.", None, len(angles), -1.0, 1.0)
        if not np.all(np.abs(signs) == 1.0):
            raise ConfigError(f"vehicle.spin_signs: each must be +1 or -1, got {signs.tolist()}")
        changes["arm_angles"], changes["spin_signs"] = custom_layout(angles, signs)
    for key in VEHICLE_SCALARS:
        if key in t:
            lo, hi = _vehicle_bounds(key)
            changes[key] = read_number(t, key, "vehicle.", None, lo, hi)
    if "inertia" in t:
        default = np.asarray(v.inertia)
        lo = INERTIA_MIN
        hi = float(f"{default.max() * VEHICLE_RANGE:.6g}")
        changes["inertia"] = read_numbers(t, "inertia", "vehicle.", None, 3, lo, hi)
    v = v.replace(**changes)
    if v.rotor_speed_min >= v.rotor_speed_max:
        raise ConfigError("vehicle.rotor_speed_min: must be below vehicle.rotor_speed_max")
    if v.motor_spin_down_ratio == 0.0 and v.motor_quadratic_down == 0.0:
        raise ConfigError(
            "vehicle.motor_spin_down_ratio: 0 with motor_quadratic_down 0 leaves "
            "the motors unable to slow down; give either a positive value"
        )
    if not float(v.max_rotor_thrust()) > 0.0:
        raise ConfigError(
            f"vehicle.thrust_coeff_linear: the rotors give no thrust at "
            f"rotor_speed_max ({float(v.max_rotor_thrust()):g} N)"
        )
    if derived:
        check_vehicle(v)
    drag = t.get("drag", True)
    if not isinstance(drag, bool):
        raise ConfigError(f"vehicle.drag: expected true or false, got {show(drag)}")
    return v if drag else v.without_drag()


def vehicle_table(v: VehicleParams) -> dict:
    """The complete ``[vehicle]`` table of ``v`` (``read_vehicle`` of it gives ``v`` back), as
    recorded in gains.json, metrics.json and a run's config.json."""
    table: dict[str, Any] = {k: float(getattr(v, k)) for k in VEHICLE_SCALARS}
    table["inertia"] = [float(x) for x in np.asarray(v.inertia)]
    table["arm_angles_deg"] = [float(np.degrees(a)) for a in np.asarray(v.arm_angles)]
    table["spin_signs"] = [int(x) for x in np.asarray(v.spin_signs)]
    return table


def vehicle_differences(a: dict, b: dict, rtol: float = 1e-6) -> list[str]:
    """The keys in which two vehicle tables differ (beyond ``rtol``). A scalar a table lacks
    (written before that key existed) is the field's default."""
    out = []
    for key in sorted(set(a) | set(b)):
        missing = getattr(VehicleParams, key, np.nan) if key in VEHICLE_SCALARS else np.nan
        x, y = np.atleast_1d(a.get(key, missing)), np.atleast_1d(b.get(key, missing))
        if x.shape != y.shape or not np.allclose(x, y, rtol=rtol, atol=0.0):
            out.append(key)
    return out


def vehicle_only(cfg: dict) -> VehicleParams:
    """The vehicle of a config that may hold nothing but ``[vehicle]`` (reproduce, acai)."""
    check_keys(cfg, {"vehicle"}, "")
    return read_vehicle(cfg)


def _table_keys(gains) -> dict[str, str]:
    """{key of a [tdc]/[pid] table: gain path}: the controller's own gains and, flat, its
    heave/yaw loops' (``climb_kp = 4``); FDI and position gains come from gains files."""
    paths = tunable.declared(gains)
    return {p.removeprefix("outer."): p for p in paths if "." not in p.removeprefix("outer.")}


def _read_gains(t, path, gains, extra=()):
    """``gains`` with each gain table ``t`` names, read within its declared valid range."""
    keys = _table_keys(gains)
    check_keys(t, set(keys) | set(extra), path)
    declared = tunable.declared(gains)
    for key, name in keys.items():
        if key in t:
            width = int(np.size(tunable.get(gains, name)))
            gains = tunable.replace(gains, name, read_gain(t, key, path, declared[name], width))
    return gains


def _controller(cfg, kind, vehicle):
    if kind == "px4":
        from hexajax.px4 import table

        return table.read(read_table(cfg, "px4"))
    if kind in ("tdc", "indi"):
        t = read_table(cfg, "tdc")
        gains = _read_gains(t, "tdc.", TDCGains.paper(vehicle), ("accel_filter", "delayed_input"))
        indi = kind == "indi"
        accel_filter = t.get("accel_filter", indi)
        if not isinstance(accel_filter, bool):
            raise ConfigError(f"tdc.accel_filter: expected true or false, got {accel_filter!r}")
        delayed = read_choice(
            t, "delayed_input", "tdc.", "actuator_model" if indi else "command", DELAYED_INPUTS
        )
        if indi and (delayed, accel_filter) != ("actuator_model", True):
            raise ConfigError(
                "tdc.delayed_input: controller indi is the actuator_model form with "
                "accel_filter = true; use controller tdc for other forms"
            )
        return TDC(gains, accel_filter=accel_filter, delayed_input=delayed)
    return PID(_read_gains(read_table(cfg, "pid"), "pid.", PIDGains.paper(vehicle)))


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
        check_keys(e, {"motor", "onset", "alpha", "rate", "offset", "reversed"}, path)
        motor = e.get("motor")
        if isinstance(motor, bool) or not isinstance(motor, int) or not 1 <= motor <= n_rotors:
            raise ConfigError(f"{path}motor: must be an integer 1..{n_rotors}, got {motor!r}")
        rate = e.get("rate", "abrupt")
        if rate != "abrupt" and (isinstance(rate, str) or isinstance(rate, bool)):
            raise ConfigError(
                f'{path}rate: expected "abrupt" or a number > 0 [1/s], got {show(rate)}'
            )
        rate = ABRUPT if rate == "abrupt" else read_number(e, "rate", path, None, 0.0, lo_open=True)
        reversed_ = e.get("reversed", False)
        if not isinstance(reversed_, bool):
            raise ConfigError(f"{path}reversed: expected true or false, got {reversed_!r}")
        out.append(
            dict(
                motor=motor,
                onset=read_number(e, "onset", path, 0.0, 0.0, duration),
                alpha=read_number(e, "alpha", path, 0.0, 0.0, 1.0),
                rate=rate,
                offset=read_number(e, "offset", path, 0.0, -1.0, 0.0),
                reversed=reversed_,
            )
        )
    return Faults.make(out) if out else Faults.none()


def _wind(cfg) -> Wind:
    if "wind" not in cfg:
        return Wind.paper()
    t = read_table(cfg, "wind")
    check_keys(
        t,
        {
            "shear_w20",
            "shear_z0_ft",
            "direction_deg",
            "gust_amplitude",
            "gust_onset",
            "gust_duration",
            "turbulence",
            "airspeed_floor",
        },
        "wind.",
    )
    return Wind(
        shear_w20=read_number(t, "shear_w20", "wind.", 0.0, 0.0, SHEAR_MAX),
        shear_z0_ft=read_number(t, "shear_z0_ft", "wind.", 0.15, 0.0, 10.0, lo_open=True),
        direction=math.radians(read_number(t, "direction_deg", "wind.", 0.0, -360.0, 360.0)),
        gust_amplitude=read_numbers(
            t, "gust_amplitude", "wind.", [0.0, 0.0, 0.0], 3, -GUST_MAX, GUST_MAX
        ),
        gust_onset=read_number(t, "gust_onset", "wind.", 1e9, 0.0, 1e9),
        gust_duration=read_number(t, "gust_duration", "wind.", 1.0, 0.0, 3600.0, lo_open=True),
        turbulence_w20=turbulence_level(t.get("turbulence", "calm"), "wind."),
        airspeed_floor=read_number(t, "airspeed_floor", "wind.", 1.0, 0.0, 10.0, lo_open=True),
    )


def _commands(cfg, duration) -> CommandSchedule:
    if "commands" not in cfg:
        return Scenario.paper(duration=duration).commands
    t = read_table(cfg, "commands")
    check_keys(t, {"times", "altitude", "roll_deg", "pitch_deg", "yaw_deg"}, "commands.")
    times = read_number_list(t, "times", "commands.", None, 0.0, duration)
    k = len(times)
    if times[0] != 0.0 or np.any(np.diff(times) <= 0):
        raise ConfigError("commands.times: must start at 0 and increase strictly")
    columns = [
        read_numbers(t, "altitude", "commands.", [10.0] * k, k, 0.0, ALTITUDE_MAX),
        np.radians(read_numbers(t, "roll_deg", "commands.", [0.0] * k, k, -45.0, 45.0)),
        np.radians(read_numbers(t, "pitch_deg", "commands.", [0.0] * k, k, -45.0, 45.0)),
        np.radians(read_numbers(t, "yaw_deg", "commands.", [0.0] * k, k, -360.0, 360.0)),
    ]
    return CommandSchedule(times, np.stack(columns, axis=1))


ALTITUDE_MAX = 1000.0  # [m] start and commanded altitude (the wind models are for low level)


def _initial(cfg, vehicle):
    t = read_table(cfg, "initial")
    check_keys(t, {"position", "velocity", "euler_deg", "body_rates"}, "initial.")
    position = read_numbers(t, "position", "initial.", [0.0, 0.0, 0.0], 3, -1e4, 1e4)
    if not 0.0 <= position[2] <= ALTITUDE_MAX:
        raise ConfigError(
            f"initial.position: altitude must be >= 0 and <= {ALTITUDE_MAX:g} m, "
            f"got {position[2]!r}"
        )
    return initial_state(
        vehicle,
        position=position,
        velocity=read_numbers(t, "velocity", "initial.", [0.0, 0.0, 0.0], 3, -50.0, 50.0),
        euler=np.radians(read_numbers(t, "euler_deg", "initial.", [0.0, 0.0, 0.0], 3, -80.0, 80.0)),
        body_rates=read_numbers(t, "body_rates", "initial.", [0.0, 0.0, 0.0], 3, -50.0, 50.0),
    )


TOP_KEYS = {
    "duration",
    "dt",
    "controller",
    "integrator",
    "seed",
    "decimation",
    "windows",
    "vehicle",
    "tdc",
    "pid",
    "px4",
    "commands",
    "faults",
    "wind",
    "initial",
    "sensors",
    "realisation",
    "flown",
}
FLOWN_SCALE = (0.5, 2.0)  # flown / model mass and inertia (beyond: a typing error)


def _flown(cfg) -> dict:
    """``[flown]``: the vehicle flown relative to the [vehicle] the controller assumes (the
    model error of a certification's worst case): ``mass_scale``, ``inertia_scale`` (one number
    or [x, y, z])."""
    t = read_table(cfg, "flown")
    check_keys(t, {"mass_scale", "inertia_scale"}, "flown.")
    lo, hi = FLOWN_SCALE
    inertia = t.get("inertia_scale", 1.0)
    inertia = (
        read_numbers(t, "inertia_scale", "flown.", None, 3, lo, hi)
        if isinstance(inertia, list)
        else np.full(3, read_number(t, "inertia_scale", "flown.", 1.0, lo, hi))
    )
    return dict(
        mass_scale=read_number(t, "mass_scale", "flown.", 1.0, lo, hi), inertia_scale=inertia
    )


def read_sensors(cfg: dict):
    """``sensors = "typical"``, or a ``[sensors]`` table: ``preset`` plus any field of
    ``hexajax.sensors.Sensors`` to override. None: the controllers read the true state."""
    from hexajax import sensors

    value = cfg.get("sensors", "ideal")
    table = {"preset": value} if isinstance(value, str) else value
    if not isinstance(table, dict):
        raise ConfigError(f"sensors: expected a preset name or a table, got {show(value)}")
    check_keys(table, {"preset", "gyro_filter", *sensors.LIMITS}, "sensors.")
    name = read_choice(table, "preset", "sensors.", "ideal", sensors.PRESET_NAMES)
    changes: dict[str, Any] = {}
    for key, (lo, hi) in sensors.LIMITS.items():
        if key in table:
            read = read_integer if isinstance(hi, int) else read_number
            changes[key] = float(read(table, key, "sensors.", None, lo, hi))
    if changes.get("truth", 0.0) not in (0.0, 1.0):  # a switch: the rollout tests truth > 0.5
        raise ConfigError(
            f"sensors.truth: must be 0 (the sensor model) or 1 (the true state), "
            f"got {changes['truth']!r}"
        )
    if "gyro_filter" in table:
        changes["gyro_filter"] = read_choice(table, "gyro_filter", "sensors.", None, GYRO_FILTERS)
    if name == "ideal" and not changes:
        return None
    if name == "ideal" and set(changes) - {"measurement_delay", "actuator_delay"}:
        raise ConfigError(
            "sensors: the ideal preset hands the controllers the true state, so "
            "only latency overrides act on it; set sensors.preset to typical or "
            "harsh"
        )
    return dataclasses.replace(sensors.Sensors.preset(name), **changes)


def build(
    cfg: dict,
    controller: str | None = None,
    duration: float | None = None,
    sensors: str | None = None,
):
    """A validated SimulationConfig from a parsed TOML table (CLI options override it)."""
    check_keys(cfg, TOP_KEYS, "")
    dur = duration if duration is not None else cfg.get("duration", 50.0)
    dur = read_number({"duration": dur}, "duration", "", None, 0.0, 3600.0, lo_open=True)
    dt = read_number(cfg, "dt", "", 0.01, 1e-4, 0.05)
    whole_steps(dur, dt)
    kind, features = check_spec(controller or cfg.get("controller", "tdc"))
    vehicle = read_vehicle(cfg)
    faults = _faults(cfg, dur, vehicle.n_rotors)
    # The paper's flight climbs for its first 6 s: its nominal window starts after that.
    start = PAPER_NOMINAL_START if "commands" not in cfg else 0.0
    if (
        "windows" in cfg
        and isinstance(cfg["windows"], list)
        and any(
            isinstance(w, (int, float)) and not isinstance(w, bool) and w > dur
            for w in cfg["windows"]
        )
    ):
        raise ConfigError(
            f"windows: {show(cfg['windows'])} reaches past the {dur:g} s flight; "
            "shorten the list, or drop `windows` for the default windows of the "
            "faults"
        )
    edges = (
        read_number_list(cfg, "windows", "", None, 0.0, dur, min_length=2, max_length=64)
        if ("windows" in cfg)
        else default_windows(faults, dur, start)
    )
    if np.any(np.diff(edges) <= 0):
        raise ConfigError("windows: need at least two strictly increasing times within the flight")
    if sensors is not None:
        cfg = {**cfg, "sensors": sensors}
    scenario = Scenario(
        sensors=read_sensors(cfg),
        commands=_commands(cfg, dur),
        faults=faults,
        wind=_wind(cfg),
        initial=_initial(cfg, vehicle),
        window_edges=edges,
        duration=dur,
        dt=dt,
        **_flown(cfg),
    )
    controller = dataclasses.replace(_controller(cfg, kind, vehicle), features=features)
    px4_file = read_table(cfg, "px4").get("params")
    check_flight(
        vehicle,
        dt,
        {"sensors.gyro_cutoff_hz": scenario.sensors},
        controllers=[controller],
        source=f"px4.params: {px4_file}: " if px4_file else "px4.",
    )
    seed = read_integer(cfg, "seed", "", 0, 0)
    realisation = (
        read_integer(cfg, "realisation", "", None, 0, 2**31 - 1) if "realisation" in cfg else None
    )
    decimation = read_integer(cfg, "decimation", "", 1, 1, scenario.n_steps)
    return SimulationConfig(
        vehicle=vehicle,
        controller=controller,
        scenario=scenario,
        seed=seed,
        integrator=read_choice(cfg, "integrator", "", "rk4", INTEGRATORS),
        decimation=decimation,
        realisation=realisation,
    )


def load(path, what: str = "--config") -> dict:
    """Parse a TOML config (the files it names relative to it: ``userfiles.load_config``);
    every problem with it is a one-line ConfigError naming it."""
    return load_config(path, what)
