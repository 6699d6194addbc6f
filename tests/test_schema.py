"""The readers themselves (hexajax/schema.py) and the inverse of the simulate reader
(hexajax/config_table.py): each reader's value and its one-line error, ``read`` of a declared
dataclass, the TOML writer against tomllib, and every kind of controller's config written and
read back to the same flight (a certification's worst cases are written this way)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import jax
import numpy as np
import pytest
import tomllib

from hexajax import config_table, fields, schema, tomlfile
from hexajax.config import build, vehicle_table
from hexajax.errors import ConfigError

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


# --- the readers ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "table, call, message",
    [
        ({"x": "3"}, lambda t: schema.read_number(t, "x", "a.", None), "a.x: expected a number"),
        ({"x": 7.0}, lambda t: schema.read_number(t, "x", "a.", None, 0.0, 5.0), "a.x: must be"),
        ({"x": 0.0}, lambda t: schema.read_number(t, "x", "", None, 0.0, lo_open=True), "x: "),
        ({"x": True}, lambda t: schema.read_number(t, "x", "", None), "x: "),
        ({"x": math.nan}, lambda t: schema.read_number(t, "x", "", None), "x: "),
        ({"x": [1.0]}, lambda t: schema.read_numbers(t, "x", "", None, 3), "x: "),
        ({"x": 2.5}, lambda t: schema.read_integer(t, "x", "", None, 0), "x: "),
        ({"x": "fast"}, lambda t: schema.read_choice(t, "x", "m.", None, ("a", "b")), "a, b"),
        ({"x": 1}, lambda t: schema.read_table(t, "x"), "x: expected a table"),
        ({"y": 1}, lambda t: schema.check_keys(t, {"x"}, "s."), "s: unknown key 'y'; allowed: x"),
        ({}, lambda t: schema.read_number(t, "x", "a.", None), "a.x"),
    ],
)
def test_each_reader_refuses_in_one_line_naming_the_key(table, call, message):
    with pytest.raises(ConfigError) as e:
        call(table)
    text = str(e.value)
    assert message in text and "\n" not in text, text


def test_readers_return_the_value_or_the_default():
    assert schema.read_number({}, "x", "", 2.5) == 2.5
    assert schema.read_number({"x": 3}, "x", "", None, 0.0, 5.0) == 3.0
    np.testing.assert_array_equal(
        schema.read_numbers({"x": [1, 2, 3]}, "x", "", None, 3), [1, 2, 3]
    )
    assert schema.read_integer({"x": 4}, "x", "", None, 0) == 4
    assert schema.turbulence_level("light", "wind.") == pytest.approx(7.7, abs=0.1)
    assert schema.turbulence_level(3.0, "wind.") == 3.0
    with pytest.raises(ConfigError, match="wind.turbulence: unknown"):
        schema.turbulence_level("gale", "wind.")


@dataclasses.dataclass(frozen=True)
class Options:
    rounds: int = fields.declared(3, 1, 10, doc="rounds")
    gain: float = fields.declared(0.5, 0.0, 1.0, unit="1")
    strict: bool = fields.declared(False)
    parts: tuple = fields.declared((), choices=("a", "b"))


def test_read_of_a_declared_dataclass_checks_every_field():
    assert schema.read({}, Options, "o.") == Options()
    got = schema.read({"rounds": 4, "gain": 0.25, "strict": True, "parts": ["b"]}, Options, "o.")
    assert got == Options(rounds=4, gain=0.25, strict=True, parts=("b",))
    cases = [
        ({"rounds": 11}, "o.rounds"),
        ({"rounds": 1.5}, "o.rounds"),
        ({"gain": -1.0}, "o.gain"),
        ({"strict": 1}, "o.strict: expected true or false"),
        ({"parts": "a"}, "o.parts: expected a list of names"),
        ({"parts": ["c"]}, "o.parts: unknown 'c'; allowed: a, b"),
        ({"bogus": 1}, "o: unknown key 'bogus'; allowed: gain, parts, rounds, strict"),
    ]
    for table, message in cases:
        with pytest.raises(ConfigError, match=message):
            schema.read(table, Options, "o.")
    spelled = schema.read({"k-rounds": 2}, Options, "--", spelling=lambda n: f"k-{n}")
    assert spelled.rounds == 2


def test_command_line_options_are_derived_from_the_declarations():
    """``add_declared`` makes one option per declared field; ``options`` lays the given ones over
    the config's table, each checked in the command line's spelling."""

    from hexajax.cli import common

    @dataclasses.dataclass(frozen=True)
    class Numbers:
        rounds: int = fields.declared(3, 1, 10, doc="rounds")
        max_gain: float = fields.declared(0.5, 0.0, 1.0, unit="1", doc="gain")
        mode: str = fields.declared("a", doc="mode", choices=("a", "b"))

    p = common.Parser(prog="t")
    common.add_declared(p, Numbers)
    assert "(default 0.5 1)" in p.format_help() and "{a,b}" in p.format_help()
    args = p.parse_args(["--max-gain", "0.75"])
    got = common.options(args, Numbers, {"rounds": 4, "max_gain": 0.1}, "t.")
    assert got == Numbers(rounds=4, max_gain=0.75, mode="a")  # the option wins, the table fills
    assert common.options(p.parse_args([]), Numbers, {}, "t.") == Numbers()
    with pytest.raises(ConfigError, match=r"^--max-gain: must be >= 0.0 and <= 1.0 1, got 2.0$"):
        common.options(p.parse_args(["--max-gain", "2"]), Numbers, {}, "t.")
    with pytest.raises(ConfigError, match=r"^t.rounds: must be an integer from 1 to 10, got 0$"):
        common.options(p.parse_args([]), Numbers, {"rounds": 0}, "t.")


def test_every_flight_length_is_whole_steps_of_its_dt():
    assert schema.whole_steps(6.0, 0.01) == 600
    assert schema.whole_steps(1.0, 0.0025) == 400
    with pytest.raises(ConfigError, match=r"^--duration: .* of --dt = 0.007, got 6.0$"):
        schema.whole_steps(6.0, 0.007, "--duration", "--dt")


def test_toml_writer_is_the_inverse_of_tomllib():
    doc = {
        "name": 'a "quoted" \\ path',
        "count": 3,
        "on": True,
        "values": [0.1, 1e-12, 3.0],
        "none": [],
        "table": {"x": 1.5, "list": [1, 2]},
        "entries": [{"motor": 1, "rate": "abrupt"}, {"motor": 2, "rate": 0.5}],
    }
    assert tomllib.loads(tomlfile.dumps(doc, "a header\n\nline")) == doc


# --- the inverse of the simulate reader -------------------------------------------------------

BASE = {
    "duration": 4.0,
    "dt": 0.005,
    "seed": 5,
    "realisation": 11,
    "integrator": "rk4",
    "commands": {"times": [0.0, 1.0], "roll_deg": [0.0, 4.0], "yaw_deg": [0.0, 170.0]},
    "faults": [
        {"motor": 2, "onset": 1.5, "alpha": 0.3, "rate": 2.0},
        {"motor": 5, "onset": 2.0, "offset": -0.1, "reversed": True},
    ],
    "wind": {"shear_w20": 2.0, "direction_deg": 30.0, "gust_amplitude": [1.0, 0.5, 0.0]},
    "initial": {"position": [1.0, 0.0, 12.0], "euler_deg": [3.0, -2.0, 40.0]},
    "flown": {"mass_scale": 1.05, "inertia_scale": [0.9, 1.1, 1.2]},
    "sensors": {"preset": "typical", "gyro_cutoff_hz": 35.0, "actuator_delay": 2},
}
KINDS = [
    ("tdc", {"tdc": {"omega_n": [3.0, 2.0], "zeta": [0.8, 0.85]}}),
    (
        "indi+fdi",
        {"tdc": {"omega_n": [4.0, 4.0], "accel_filter": True, "delayed_input": "actuator_model"}},
    ),
    ("pid+hold", {"pid": {"angle_gain": [5.0, 5.0]}}),
    ("px4", {"px4": {"MC_ROLL_P": 5.5}}),
    ("px4+wls", {"px4": {"params": str(EXAMPLES / "typhoon_h480.params")}}),
    ("px4+fdi", {"px4": {"airframe": "typhoon_h480", "MC_PITCH_P": 7.0}}),  # the PX4 example's
]


def _same(a, b):
    leaves_a, tree_a = jax.tree.flatten(a)
    leaves_b, tree_b = jax.tree.flatten(b)
    assert tree_a == tree_b
    for x, y in zip(leaves_a, leaves_b):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("spec, tables", KINDS, ids=[k for k, _ in KINDS])
def test_a_written_config_reads_back_as_the_same_flight(spec, tables, tmp_path):
    cfg = {**BASE, "controller": spec, **tables}
    if spec.startswith("px4+"):  # the Typhoon's parameter file brings its own geometry
        cfg["vehicle"] = tomllib.loads((EXAMPLES / "typhoon.toml").read_text())["vehicle"]
    sim = build(cfg)
    px4 = cfg.get("px4", {})
    source = {k: px4[k] for k in ("params", "airframe") if k in px4} or None
    path = tmp_path / "case.toml"
    path.write_text(tomlfile.dumps(config_table.table(sim, source)))
    again = build(tomllib.loads(path.read_text()))
    assert again.controller.features == sim.controller.features
    _same(again.controller, sim.controller)
    _same(again.scenario, sim.scenario)
    _same(again.vehicle, sim.vehicle)
    assert (again.seed, again.realisation, again.integrator, again.decimation) == (
        sim.seed,
        sim.realisation,
        sim.integrator,
        sim.decimation,
    )
    assert vehicle_table(again.vehicle) == vehicle_table(sim.vehicle)


def test_a_px4_airframe_is_not_written_without_its_source():
    cfg = {**BASE, "controller": "px4", "px4": {"params": str(EXAMPLES / "typhoon_h480.params")}}
    cfg["vehicle"] = tomllib.loads((EXAMPLES / "typhoon.toml").read_text())["vehicle"]
    sim = build(cfg)
    if sim.controller.airframe is None and sim.controller.thr_mdl_fac == 0.0:
        pytest.skip("the parameter file brings no airframe")
    with pytest.raises(ValueError, match="px4_source"):
        config_table.table(sim)


def test_a_px4_tune_names_its_airframe_for_its_worst_cases():
    # A px4 tune's certification writes its worst cases with the tune's own [px4] source (the
    # Typhoon example names an airframe): without it the writer refused, and the tune crashed.
    from types import SimpleNamespace

    from tuning.report import px4_source

    def cfg(kind, px4):
        return SimpleNamespace(kind=kind, raw={"px4": px4})

    assert px4_source(cfg("px4+fdi", {"airframe": "typhoon_h480", "MC_ROLL_P": 6})) == {
        "airframe": "typhoon_h480"
    }
    assert px4_source(cfg("px4", {"params": "/abs/x.params"})) == {"params": "/abs/x.params"}
    assert px4_source(cfg("px4", {})) is None and px4_source(cfg("tdc+fdi", {})) is None


def test_tune_tables_read_from_their_declarations():
    """[optimizer] and [adversarial] are declared tables: the reader is schema.read, the
    reference walks the same declarations."""
    from hexajax.reference import declared_rows
    from tuning.config import OptimizerSettings
    from tuning.minmax import Alternation

    assert schema.read({}, OptimizerSettings, "optimizer.") == OptimizerSettings()
    got = schema.read({"learning_rate": 0.2, "remat": False}, OptimizerSettings, "optimizer.")
    assert got.learning_rate == 0.2 and got.remat is False
    for table, message in [
        ({"learning_rate": 0.0}, r"^optimizer.learning_rate: must be > 0.0 and <= 10.0, got 0.0$"),
        ({"name": "lbfgs"}, r"^optimizer.name: unknown 'lbfgs'; allowed: adam, adamw"),
        ({"remat": 1}, r"^optimizer.remat: expected true or false, got 1$"),
    ]:
        with pytest.raises(ConfigError, match=message):
            schema.read(table, OptimizerSettings, "optimizer.")
    with pytest.raises(ConfigError, match=r"^adversarial.starts: must be an integer from 1 to"):
        schema.read({"starts": 0}, Alternation, "adversarial.")
    rows = declared_rows(OptimizerSettings, OptimizerSettings(iterations=120))
    assert rows["iterations"][0] == "120" and rows["learning_rate"][1] == "> 0 and <= 10"


def test_presets_are_instances_that_a_config_overrides_key_by_key():
    """A preset (tune, sweep, sensors) is an instance of the tables it sets; its table
    (schema.preset_table) reads back to the same instances, and a config's keys replace the
    preset's one by one, the rest of each table kept."""
    from hexajax import sensors
    from hexajax.sweep import config as sweep_config
    from tuning import config as tune_config
    from tuning.ensemble import SplitSpec

    for presets in (tune_config.PRESETS, sweep_config.PRESETS):
        for preset in presets.values():
            written = schema.preset_table(preset)
            for name, section in vars(preset).items():
                if dataclasses.is_dataclass(section):
                    assert schema.read(written.get(name, {}), type(section), "") == section
    quick = tune_config.PRESETS["quick"]
    assert schema.table(quick.validation)["turbulence"] == ["light", "moderate"]  # as typed
    assert "sensors" not in schema.table(quick.test)  # the class default: derived, not written
    cfg = tune_config.build({"validation": {"onsets": [2.0]}, "optimizer": {"iterations": 7}})
    assert cfg.splits["validation"] == dataclasses.replace(quick.validation, onsets=(2.0,))
    assert cfg.optimizer == dataclasses.replace(quick.optimizer, iterations=7)
    assert cfg.splits["train"] == quick.train and cfg.preset == "quick"
    full = tune_config.build(preset="full")
    assert full.splits["train"] == tune_config.PRESETS["full"].train
    assert full.flight == tune_config.PRESETS["full"].flight
    sweep = sweep_config.build({"axes": {"seeds": 1}}, preset="full")
    axes = sweep_config.PRESETS["full"].axes
    assert (sweep.onsets, sweep.gust, sweep.seeds) == (axes.onsets, axes.gust, 1)
    assert (
        sensors.Sensors.preset("harsh").attitude_kp == sensors.Sensors.preset("typical").attitude_kp
    )
    assert schema.table(SplitSpec()) == {}


def test_a_sensors_table_is_read_over_its_preset_instance():
    """[sensors]: schema.read of the Sensors declarations over the named preset; a latency is
    a whole number of steps."""
    from hexajax.config import read_sensors
    from hexajax.sensors import Sensors

    harsh = Sensors.preset("harsh")
    got = read_sensors({"sensors": {"preset": "harsh", "gyro_noise": 1e-3, "actuator_delay": 1}})
    assert got == dataclasses.replace(harsh, gyro_noise=1e-3, actuator_delay=1.0)
    assert read_sensors({"sensors": "typical"}) == Sensors.preset("typical")
    assert read_sensors({}) is None
    for table, message in [
        ({"measurement_delay": 1.5}, r"^sensors.measurement_delay: must be an integer from 0 to 2"),
        ({"preset": "typical", "truth": 0.5}, r"^sensors.truth: must be 0 .* or 1"),
        ({"gyro_noise": 0.01}, r"^sensors: the ideal preset hands the controllers the true state"),
        ({"speed": 1}, r"^sensors: unknown key 'speed'; allowed: accel_bias"),
    ]:
        with pytest.raises(ConfigError, match=message):
            read_sensors({"sensors": table})


def test_flight_tables_read_from_their_declarations():
    """[wind], [initial] and [flown] of a simulate config, [flight], [weights], [objective] and
    [cmaes] of a tune and its [envelope]: each is one declared dataclass, read by schema.read,
    with its defaults the core object's own (a [wind] table without a gust never gusts: inf,
    as Wind's default, not a stand-in 1e9)."""
    from hexajax.flight_tables import (
        CommandsTable,
        FaultEntry,
        FlightSettings,
        FlownTable,
        InitialTable,
        WindTable,
    )
    from hexajax.sweep.config import Axes, SweepSettings
    from hexajax.vehicle import VehicleParams
    from hexajax.wind import Wind
    from tuning.config import CmaesTable, ObjectiveTable, TuneSettings
    from tuning.ensemble import Flight, SplitSpec
    from tuning.envelope import Draws, Envelope
    from tuning.objective import CostWeights

    calm = schema.read({}, WindTable, "wind.").wind()
    assert dataclasses.asdict(calm).keys() == dataclasses.asdict(Wind()).keys()
    assert calm.gust_onset == math.inf and calm.turbulence_w20 == 0.0
    wind = schema.read({"turbulence": "light", "direction_deg": 90.0}, WindTable, "wind.").wind()
    assert wind.turbulence_w20 == pytest.approx(7.7, abs=0.1)
    assert wind.direction == pytest.approx(math.pi / 2)
    assert schema.read({"inertia_scale": 1.2}, FlownTable, "flown.").inertia_scale == (1.2,) * 3
    shaped = schema.read({"inertia_scale": [1.0, 1.2, 0.9]}, FlownTable, "flown.")
    assert shaped.inertia_scale == (1.0, 1.2, 0.9)
    commands = schema.read({"times": [0.0, 2.0], "roll_deg": [0.0, 5.0]}, CommandsTable, "c.")
    np.testing.assert_allclose(commands.columns()[:, :2], [[10.0, 0.0], [10.0, math.radians(5)]])
    with pytest.raises(ConfigError, match=r"^commands.altitude: expected a list of 2 numbers"):
        schema.read({"times": [0.0, 2.0], "altitude": [1.0]}, CommandsTable, "c.").columns()
    assert schema.read({"rate": 0.5}, FaultEntry, "f.").rate == 0.5
    assert schema.read({}, FaultEntry, "f.").rate == math.inf  # abrupt
    # a vehicle's bounds are its declarations: within a factor of 100 of the default vehicle's
    mass = next(f for f in dataclasses.fields(VehicleParams) if f.name == "mass")
    assert (mass.metadata["schema"].lo, mass.metadata["schema"].hi) == (0.0153, 153.0)
    robust = ObjectiveTable(risk="cvar")
    assert schema.read({"alpha": 0.1}, ObjectiveTable, "objective.", base=robust).risk == "cvar"
    for table, cls, where, message in [
        ({"turbulence": "gale"}, WindTable, "wind.", r"^wind.turbulence: unknown 'gale'"),
        ({"turbulence": 60}, WindTable, "wind.", r"^wind.turbulence: must be >= 0.0 and <= 50"),
        ({"gust_amplitude": [1, 2]}, WindTable, "wind.", r"^wind.gust_amplitude: expected a list"),
        ({"gust_onset": math.inf}, WindTable, "wind.", r"^wind.gust_onset: must be"),
        ({"position": [0, 0, -1]}, InitialTable, "initial.", r"altitude must be >= 0"),
        ({"inertia_scale": [1, 3, 1]}, FlownTable, "flown.", r"^flown.inertia_scale: must be"),
        ({"dt": 1.0}, Flight, "flight.", r"^flight.dt: must be >= 0.001 and <= 0.05 s, got 1"),
        ({"crash": -1}, CostWeights, "weights.", r"^weights.crash: must be >= 0.0, got -1$"),
        ({"risk": "max"}, ObjectiveTable, "objective.", r"^objective.risk: unknown 'max'"),
        ({"popsize": 1.5}, CmaesTable, "cmaes.", r"^cmaes.popsize: must be 0 .* from 2 to 4096"),
        ({"mass_scale": [1.2, 0.8]}, Envelope, "envelope.", r"0.5 <= low <= high <= 2, got"),
        ({"train": 0}, Draws, "envelope.", r"^envelope.train: must be an integer from 1"),
        ({"rate": "slow"}, FaultEntry, "faults[0].", r'^faults\[0\].rate: expected "abrupt"'),
        ({"motor": 13}, FaultEntry, "faults[0].", r"^faults\[0\].motor: must be an integer"),
        ({"times": [1.0]}, CommandsTable, "commands.", r"^commands.times: must start at 0"),
        ({"controller": "lqr"}, FlightSettings, "", r"^controller: unknown controller 'lqr'"),
        ({"windows": [3.0, 1.0]}, FlightSettings, "", r"^windows: need at least two strictly"),
        ({"method": "bfgs"}, TuneSettings, "", r"^method: unknown 'bfgs'"),
        ({"onsets": [2, 2.0]}, SplitSpec, "train.", r"^train.onsets: 2 is listed twice"),
        ({"turbulence": ["off", "calm"]}, Axes, "axes.", r"'off' and 'calm' are one value"),
        ({"manoeuvre": "loop"}, SweepSettings, "", r"^manoeuvre: unknown 'loop'"),
        ({"mass": 1e5}, VehicleParams, "vehicle.", r"^vehicle.mass: must be >= 0.0153"),
    ]:
        with pytest.raises(ConfigError, match=message):
            schema.read(table, cls, where)


def test_the_config_reference_walks_the_declared_tables():
    """A declared table's row is its declaration: default, the accepted values (a parser's in
    its own words) and the unit with the meaning."""
    from hexajax.flight_tables import FlownTable, WindTable
    from hexajax.reference import declared_rows
    from tuning.envelope import Envelope

    wind = declared_rows(WindTable)
    assert wind["gust_amplitude"][:2] == ("[0, 0, 0]", "3 numbers, each >= -20 and <= 20")
    assert wind["turbulence"][1].startswith("calm | light | moderate | severe, or W20")
    assert declared_rows(FlownTable)["inertia_scale"][1].startswith("one number or 3")
    assert declared_rows(Envelope)["onset_s"][1] == "[low, high], 0 <= low <= high <= 10000"
