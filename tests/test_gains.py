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
            value = (getattr(flown, n.split(".", 1)[1]) if is_sensor(n)
                     else tunable.get(gains, gain_path(n)))  # fmt: skip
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


@pytest.mark.parametrize("kind, free", [
    ("pid", ["pid.rate_gain", "outer.climb_kp"]),
    ("indi", ["tdc.accel_filter_bandwidth", "outer.yaw_rate_kp"]),
])  # fmt: skip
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
    space = GainSpace.for_controller(controller, V, [n for n in catalogue(controller)
                                                     if not is_sensor(n)])  # fmt: skip
    z = space.unflatten(np.random.default_rng(2).normal(0.0, 1.0, space.size))
    tuned = space.to_gains(z, controller.gains)
    path = tmp_path / "gains.json"
    path.write_text(json.dumps({"controller": kind, "tuned": gains_file.gains_table(tuned)}))
    flown = gains_file.read(path, gains_file.paper_controller(kind, V))
    assert gains_file.form_of(flown) == kind
    for name in tunable.declared(tuned):
        np.testing.assert_allclose(tunable.get(flown.gains, name), tunable.get(tuned, name))
