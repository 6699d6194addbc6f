"""hexajax (float64) against the independent NumPy reference of experiments/benchmarks."""

import importlib.util
import math
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

import hexajax as hj
from hexajax import fault_sets
from hexajax.scenario import CommandSchedule

PATH = Path(__file__).resolve().parents[1] / "experiments" / "benchmarks" / "numpy_reference.py"
spec = importlib.util.spec_from_file_location("numpy_reference", PATH)
ref = importlib.util.module_from_spec(spec)
sys.modules["numpy_reference"] = ref  # dataclasses look their module up
spec.loader.exec_module(ref)

CASES = ["none", "F1:3", "F2:4:0.5:incipient+F1:1", "F3:2:-0.15", "F4:5"]


@pytest.fixture(scope="module")
def flights():
    vehicle = hj.VehicleParams.default()
    duration, onset = 3.0, 1.2
    schedule = CommandSchedule.step_manoeuvre(duration)
    scenarios = [
        hj.Scenario(
            commands=schedule,
            faults=fault_sets.to_faults(c, onset, 0.6, size=2),
            wind=hj.Wind.calm(),
            initial=hj.initial_state(vehicle, position=(0, 0, 10.0)),
            window_edges=np.array([0.0, duration]),
            duration=duration,
        )
        for c in CASES
    ]
    keys = np.stack([np.asarray(jax.random.PRNGKey(0))] * len(CASES))
    traj = hj.simulate_ensemble(
        vehicle, hj.TDC.paper(vehicle), hj.stack(scenarios), keys, record=True
    )
    times, values = np.asarray(schedule.times), np.asarray(schedule.values)

    def commands(t):
        row = values[max(np.searchsorted(times, t, side="right") - 1, 0)]
        return np.tile(row, (len(CASES), 1))

    faults = [
        [dict(e, onset=onset + 0.6 * k) for k, e in enumerate(fault_sets.parse(c))] for c in CASES
    ]
    p = hj.TDCGains.paper(vehicle)
    gains = ref.Gains(
        np.asarray(p.omega_n), np.asarray(p.zeta), np.asarray(p.b_hat_inv), np.asarray(p.tau)
    )
    out = ref.simulate(ref.Vehicle.from_hexajax(vehicle), gains, faults, commands, duration)
    return traj, out


def test_closed_loop_trajectories_agree_with_the_numpy_reference(flights):
    traj, out = flights
    # hexajax records the state before each step: samples 0..n−1 are the reference's 0..n−1
    n = np.asarray(traj.t).shape[1]
    euler = np.moveaxis(out["euler"][:n], 0, 1)  # (members, steps, 3)
    position = np.moveaxis(out["position"][:n], 0, 1)
    rotor = np.moveaxis(out["rotor_speed"][:n], 0, 1)
    crashed = np.asarray(traj.crashed).any(axis=1)
    ok = ~crashed  # a reversed rotor (F4) crashes; the reference has no crash handling
    assert ok[:4].all()
    np.testing.assert_allclose(np.asarray(traj.euler)[ok], euler[ok], atol=1e-9)
    np.testing.assert_allclose(np.asarray(traj.position)[ok], position[ok], atol=1e-9)
    np.testing.assert_allclose(np.asarray(traj.rotor_speed)[ok], rotor[ok], rtol=1e-9, atol=1e-7)
    # the faults did something: roll deviates by more than a degree after the F1 fault
    assert np.abs(euler[1, :, 0] - euler[0, :, 0]).max() > math.radians(1.0)


def test_reversed_rotor_agrees_until_the_crash(flights):
    traj, out = flights
    crashed = np.asarray(traj.crashed)[4]
    end = int(np.argmax(crashed)) if crashed.any() else crashed.size
    end = max(end - 1, 1)
    euler = out["euler"][:end, 4]
    np.testing.assert_allclose(np.asarray(traj.euler)[4, :end], euler, atol=1e-8)
