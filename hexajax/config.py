"""TOML configs for ``hexajax simulate``: validated in Python before anything is compiled.

Every error is a ``ConfigError`` with one line naming the key and the allowed values. A config
starts from the paper's §4 flight and overrides what it names (see ``examples/paper.toml``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from hexajax import fields, tunable
from hexajax.control import KINDS, PID, TDC, PIDGains, TDCGains
from hexajax.control.features import check_spec
from hexajax.control.tdc import DELAYED_INPUTS
from hexajax.dynamics import initial_state
from hexajax.errors import ConfigError
from hexajax.faults import Faults
from hexajax.flight_tables import (
    MAX_ROTORS,
    CommandsTable,
    FaultEntry,
    FlightSettings,
    FlownTable,
    InitialTable,
    WindTable,
)
from hexajax.layout import LAYOUTS, custom_layout
from hexajax.modes import GYRO_FILTERS
from hexajax.scenario import CommandSchedule, Scenario, default_windows
from hexajax.schema import (
    check_keys,
    read,
    read_choice,
    read_field,
    read_gain,
    read_number_list,
    read_numbers,
    read_table,
    show,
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

_DECLARED = fields.specs(VehicleParams)
VEHICLE_SCALARS = tuple(k for k, spec in _DECLARED.items() if not spec.length)


VEHICLE_KEYS = set(VEHICLE_SCALARS) | {
    "layout",
    "inertia",
    "drag",
    "arm_angles_deg",
    "spin_signs",
    "preset",
}
VEHICLE_PRESETS = ("firefly", "typhoon_h480")  # the default vehicle; PX4 SITL's hexacopter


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
    for key, spec in _DECLARED.items():
        if key in t:
            changes[key] = read_field(t, key, "vehicle.", spec, 0.0)  # every one a number
    if "inertia" in changes:
        changes["inertia"] = np.asarray(changes["inertia"])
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
        motor = e.get("motor")  # required, and within this vehicle's rotors
        if isinstance(motor, bool) or not isinstance(motor, int) or not 1 <= motor <= n_rotors:
            raise ConfigError(f"{path}motor: must be an integer 1..{n_rotors}, got {show(motor)}")
        entry = read(e, FaultEntry, path)
        if entry.onset > duration:
            raise ConfigError(
                f"{path}onset: must be within the flight (<= {duration:g} s), got {entry.onset:g}"
            )
        out.append(dataclasses.asdict(entry))
    return Faults.make(out) if out else Faults.none()


def _wind(cfg) -> Wind:
    if "wind" not in cfg:
        return Wind.paper()
    return read(read_table(cfg, "wind"), WindTable, "wind.").wind()


def _commands(cfg, duration) -> CommandSchedule:
    if "commands" not in cfg:
        return Scenario.paper(duration=duration).commands
    t = read(read_table(cfg, "commands"), CommandsTable, "commands.")
    if "times" not in read_table(cfg, "commands"):
        raise ConfigError("commands.times: required, the times [s] the set-points start at")
    if t.times[-1] > duration:
        raise ConfigError(
            f"commands.times: must be within the flight (<= {duration:g} s), got {t.times[-1]:g}"
        )
    return CommandSchedule(np.asarray(t.times), t.columns())


def _initial(cfg, vehicle):
    t = read(read_table(cfg, "initial"), InitialTable, "initial.")
    return initial_state(
        vehicle,
        position=np.asarray(t.position),
        velocity=np.asarray(t.velocity),
        euler=np.radians(t.euler_deg),
        body_rates=np.asarray(t.body_rates),
    )


SETTINGS = {f.name for f in dataclasses.fields(FlightSettings)}
TABLES = {"vehicle", "tdc", "pid", "px4", "commands", "faults", "wind", "initial", "sensors"}
TOP_KEYS = SETTINGS | TABLES | {"flown"}


def _flown(cfg) -> dict:
    """``[flown]``: the vehicle flown relative to the [vehicle] the controller assumes."""
    t = read(read_table(cfg, "flown"), FlownTable, "flown.")
    return dict(
        mass_scale=t.mass_scale,
        inertia_scale=np.asarray(t.inertia_scale),
        thrust_scale=t.thrust_scale,
        motor_lag_scale=t.motor_lag_scale,
    )


def read_sensors(cfg: dict):
    """``sensors = "typical"``, or a ``[sensors]`` table: ``preset`` plus any field of
    ``hexajax.sensors.Sensors`` to override. None: the controllers read the true state."""
    from hexajax import sensors

    value = cfg.get("sensors", "ideal")
    table = {"preset": value} if isinstance(value, str) else value
    if not isinstance(table, dict):
        raise ConfigError(f"sensors: expected a preset name or a table, got {show(value)}")
    check_keys(table, {"preset", "gyro_filter", *fields.specs(sensors.Sensors)}, "sensors.")
    name = read_choice(table, "preset", "sensors.", "ideal", sensors.PRESET_NAMES)
    given = {k: v for k, v in table.items() if k not in ("preset", "gyro_filter")}
    suite = read(given, sensors.Sensors, "sensors.", base=sensors.Sensors.preset(name))
    if suite.truth not in (0.0, 1.0):  # a switch: the rollout tests truth > 0.5
        raise ConfigError(
            f"sensors.truth: must be 0 (the sensor model) or 1 (the true state), "
            f"got {suite.truth!r}"
        )
    if "gyro_filter" in table:
        filtered = read_choice(table, "gyro_filter", "sensors.", None, GYRO_FILTERS)
        suite = dataclasses.replace(suite, gyro_filter=filtered)
        given["gyro_filter"] = filtered
    if name == "ideal" and not given:
        return None
    if name == "ideal" and set(given) - {"measurement_delay", "actuator_delay"}:
        raise ConfigError(
            "sensors: the ideal preset hands the controllers the true state, so "
            "only latency overrides act on it; set sensors.preset to typical or "
            "harsh"
        )
    return suite


def build(
    cfg: dict,
    controller: str | None = None,
    duration: float | None = None,
    sensors: str | None = None,
):
    """A validated SimulationConfig from a parsed TOML table (CLI options override it)."""
    check_keys(cfg, TOP_KEYS, "")
    given = {k: v for k, v in cfg.items() if k in SETTINGS}
    given |= {"duration": duration} if duration is not None else {}
    given |= {"controller": controller} if controller is not None else {}
    top = read(given, FlightSettings, "")
    dur, dt = top.duration, top.dt
    whole_steps(dur, dt)
    kind, features = check_spec(top.controller)
    vehicle = read_vehicle(cfg)
    faults = _faults(cfg, dur, vehicle.n_rotors)
    # The paper's flight climbs for its first 6 s: its nominal window starts after that.
    start = PAPER_NOMINAL_START if "commands" not in cfg else 0.0
    if top.windows and top.windows[-1] > dur:
        raise ConfigError(
            f"windows: {show(cfg['windows'])} reaches past the {dur:g} s flight; "
            "shorten the list, or drop `windows` for the default windows of the "
            "faults"
        )
    edges = np.asarray(top.windows) if top.windows else default_windows(faults, dur, start)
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
    if top.decimation > scenario.n_steps:
        raise ConfigError(
            f"decimation: must be an integer from 1 to {scenario.n_steps} (the flight's "
            f"steps), got {top.decimation}"
        )
    return SimulationConfig(
        vehicle=vehicle,
        controller=controller,
        scenario=scenario,
        seed=top.seed,
        integrator=top.integrator,
        decimation=top.decimation,
        realisation=top.realisation,
    )


def load(path, what: str = "--config") -> dict:
    """Parse a TOML config (the files it names relative to it: ``userfiles.load_config``);
    every problem with it is a one-line ConfigError naming it."""
    return load_config(path, what)
