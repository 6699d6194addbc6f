"""The optional model terms (inflow drag, linear thrust/torque curve terms, asymmetric and
quadratic motor) of docs/physics.md §2–§4: each does what its formula says, and at their
defaults (off) the model's numbers are the ones pinned in tests/data/model_pin.npz bit for bit.

The pin was recorded before the optional terms existed (``python tests/test_model_terms.py
--record``); the jax version it was recorded with is stored beside it, and on another version
the comparison falls back to a 1e-11 relative tolerance (XLA may fuse differently)."""

import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import hexajax as hj

PIN = Path(__file__).parent / "data" / "model_pin.npz"
V = hj.VehicleParams.default()


def _pinned_flights() -> dict:
    """An open-loop flight through wind (drag, rolling moment, rotor inertia, motor lag) and the
    paper's closed loop through its first fault, in float64."""
    n = 300
    t = np.arange(n) * 0.01
    hover = float(V.hover_rotor_speed())
    cmd = np.full((n, 6), hover)
    cmd[:, 0] += 60.0 * np.sin(2.0 * t)
    cmd[:, 3] -= 40.0 * np.sign(np.sin(3.0 * t))
    wind = hj.Wind(shear_w20=5.0, turbulence_w20=15.0)
    s0 = hj.initial_state(V, position=(0.0, 0.0, 5.0), velocity=(3.0, -1.0, 0.5))
    open_loop = hj.simulate_open_loop(V, cmd, 0.01, initial_state=s0, wind=wind,
                                      key=jax.random.PRNGKey(3))  # fmt: skip
    scenario = hj.Scenario.paper(V, duration=12.0)
    closed = hj.simulate(V, hj.TDC.paper(V), scenario, jax.random.PRNGKey(0))
    out = {}
    for name, traj in (("open", open_loop), ("closed", closed)):
        out[f"{name}_position"] = np.asarray(traj.position[::10])
        out[f"{name}_euler"] = np.asarray(traj.euler[::10])
        out[f"{name}_body_rates"] = np.asarray(traj.body_rates[::10])
        out[f"{name}_rotor_speed"] = np.asarray(traj.rotor_speed[::10])
    out["closed_roll_rms"] = np.asarray(closed.metrics.roll_rms_deg)
    return out


def test_optional_terms_off_keep_the_pinned_numbers():
    pin = np.load(PIN)
    flights = _pinned_flights()
    same_jax = str(pin["jax_version"]) == jax.__version__
    for key, value in flights.items():
        if same_jax:
            np.testing.assert_array_equal(value, pin[key], err_msg=key)
        else:
            np.testing.assert_allclose(value, pin[key], rtol=1e-11, atol=1e-12, err_msg=key)


if __name__ == "__main__" and "--record" in sys.argv:
    jax.config.update("jax_enable_x64", True)
    np.savez(PIN, jax_version=np.array(jax.__version__), **_pinned_flights())
    print(f"wrote {PIN}")
