"""Declared gains: every gain of every controller stays in its bounds, gradients of PID,
heave-loop and filter gains match finite differences, gains files of every controller."""

import json

import numpy as np
import pytest
from test_tuning import TINY, _central_difference, _objective_value

from hexajax import gains_file, tunable
from hexajax.control import PID, TDC
from hexajax.sensors import Sensors
from hexajax.vehicle import VehicleParams
from tuning import config, run
from tuning.params import GainSpace, catalogue, gain_path, is_sensor

V = VehicleParams.default()
KINDS = {"tdc": TDC.paper(V), "indi": TDC.indi(vehicle=V), "pid": PID.paper(V)}


@pytest.mark.parametrize("kind", list(KINDS))
def test_every_declared_gain_stays_inside_its_bounds(kind):
    """Any z — what adam, CMA-ES and random search propose — maps inside every bound."""
    controller = KINDS[kind]
    names = list(catalogue(controller))
    assert any(n.startswith("outer.") for n in names) and any(is_sensor(n) for n in names)
    space = GainSpace.for_controller(controller, V, names)
    sensors = Sensors.preset("typical")
    rng = np.random.default_rng(1)
    for scale in (1.0, 50.0):
        z = space.unflatten(rng.normal(0.0, scale, space.size))
        gains, flown = space.to_gains(z, controller.gains), space.to_sensors(z, sensors)
        for n in names:
            lo, hi = space.bounds(n)
            value = (
                getattr(flown, n.split(".", 1)[1])
                if is_sensor(n)
                else tunable.get(gains, gain_path(n))
            )
            assert np.shape(value) == (() if len(lo) == 1 else (2,)), n
            value = np.atleast_1d(np.asarray(value, dtype=float))
            assert np.all(value >= lo * (1 - 1e-12)) and np.all(value <= hi * (1 + 1e-12)), n
        if scale == 1.0:
            values = {n: float(getattr(flown, n.split(".", 1)[1])) for n in names if is_sensor(n)}
            back = space.flatten(space.from_gains(gains, values))
            np.testing.assert_allclose(back, space.flatten(z), atol=1e-8)


def test_unknown_and_unused_gains_are_refused():
    with pytest.raises(ValueError, match="unknown gain 'omega_n' for the pid controller"):
        GainSpace.for_controller(KINDS["pid"], V, ["omega_n"])
    with pytest.raises(ValueError, match="INDI form reads it"):
        GainSpace.for_controller(KINDS["tdc"], V, ["accel_filter_bandwidth"])
    names = GainSpace.for_controller(KINDS["indi"], V, ["accel_filter_bandwidth", "climb_kp"])
    assert names.names == ("tdc.accel_filter_bandwidth", "outer.climb_kp")


@pytest.mark.parametrize(
    "kind, free",
    [
        ("pid", ["pid.rate_gain", "outer.climb_kp"]),
        ("indi", ["tdc.accel_filter_bandwidth", "outer.yaw_rate_kp"]),
    ],
)
def test_gradient_of_pid_outer_and_filter_gains_matches_finite_differences(kind, free):
    p = run.setup(config.build(dict(TINY, free=free), controller=kind))
    obj = p.objectives["train"]
    value, grad = obj.value_and_grad(p.z0, "reverse")
    fd = _central_difference(_objective_value(obj), p.z0, p.space)
    g = np.asarray(p.space.flatten(grad))
    assert np.isfinite(float(value)) and np.all(np.abs(fd) > 0)
    np.testing.assert_allclose(g, fd, rtol=1e-4, atol=1e-6 * np.abs(fd).max())


@pytest.mark.parametrize("kind", list(KINDS))
def test_gains_files_of_every_controller_round_trip(kind, tmp_path):
    controller = KINDS[kind]
    space = GainSpace.for_controller(
        controller, V, [n for n in catalogue(controller) if not is_sensor(n)]
    )
    z = space.unflatten(np.random.default_rng(2).normal(0.0, 1.0, space.size))
    tuned = space.to_gains(z, controller.gains)
    path = tmp_path / "gains.json"
    path.write_text(json.dumps({"controller": kind, "tuned": gains_file.gains_table(tuned)}))
    flown = gains_file.read(path, gains_file.paper_controller(kind, V))
    assert gains_file.form_of(flown) == kind
    for name in tunable.declared(tuned):
        np.testing.assert_allclose(tunable.get(flown.gains, name), tunable.get(tuned, name))


def test_every_gain_declares_a_valid_range_around_its_tuning_range():
    from hexajax.control import OuterGains

    for obj in (*[c.gains for c in KINDS.values()], OuterGains(), Sensors()):
        for name, rng in tunable.declared(obj).items():
            lo, hi = rng.valid
            assert lo <= rng.lo < rng.hi <= hi or rng.per_inertia, name
            value = np.asarray(tunable.get(obj, name), dtype=float)
            if not (isinstance(obj, Sensors) or rng.per_inertia):  # paper values accepted
                assert all(rng.accepts(float(v)) for v in value.ravel()), name


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: __import__("hexajax").control.FDIGains(threshold=1000.0), "FDIGains.threshold"),
        (lambda: __import__("hexajax").control.FDIGains(bandwidth=0.0), "FDIGains.bandwidth"),
        (lambda: __import__("hexajax").control.FDIGains(isolation=0), "FDIGains.isolation"),
        (lambda: __import__("hexajax").control.OuterGains(climb_kp=-1.0), "OuterGains.climb_kp"),
        (lambda: __import__("hexajax").control.PositionGains(kp=1e400), "PositionGains.kp"),
    ],
)
def test_gains_constructors_refuse_values_outside_the_declared_range(make, field):
    with pytest.raises(ValueError, match=field):
        make()


def test_constructors_leave_arrays_and_traced_values_to_the_readers():
    import jax

    from hexajax.control import FDIGains
    from hexajax.rollout import stack

    both = stack([FDIGains(), FDIGains(threshold=1.2)])  # arrays: not re-checked
    assert np.asarray(both.threshold).shape == (2,)
    doubled = jax.jit(lambda g: jax.tree.map(lambda x: 10.0 * x, g))(FDIGains())
    # 10 × 0.52 = 5.2 > the valid 2.0: traced, then rebuilt, with no check on the way
    assert float(doubled.threshold) == pytest.approx(10.0 * FDIGains().threshold)


def test_gains_file_refuses_two_spellings_and_out_of_range_fdi(tmp_path):
    from hexajax.control import make
    from hexajax.errors import ConfigError

    path = tmp_path / "g.json"
    base = make("tdc+fdi", vehicle=V)
    two = {"omega_n": {"roll": 1, "pitch": 1}, "tdc.omega_n": {"roll": 2, "pitch": 2}}
    path.write_text(json.dumps({"controller": "tdc", "tuned": two}))
    with pytest.raises(ConfigError, match="names the gain omega_n twice"):
        gains_file.read(path, base)
    path.write_text(
        json.dumps({"controller": "tdc", "tuned": {"outer.fdi.threshold": {"value": 2.5}}})
    )
    with pytest.raises(ConfigError, match=r"outer.fdi.threshold: must be > 0.0 and <= 2.0"):
        gains_file.read(path, base)


def test_specs_of_one_controller_have_one_canonical_form():
    from hexajax.control.features import canonical, check_spec

    for spec in ("tdc+hold+fdi", "tdc+fdi+hold", "tdc+wls+fdi+hold", "tdc+hold+wls+fdi"):
        assert canonical(*check_spec(spec)) == "tdc+fdi+hold"
    assert canonical(*check_spec("pid+wls")) == "pid+wls"
    assert config.build(dict(TINY), controller="tdc+fdi+wls").kind == "tdc+fdi"
