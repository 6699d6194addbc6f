"""The optional model terms (inflow drag, linear thrust/torque curve terms, asymmetric and
quadratic motor) of docs/physics.md §2–§4: each does what its formula says, and at their
defaults (off) the model's numbers are the ones pinned in tests/data/model_pin.npz.

The pin was recorded before the optional terms existed (``python tests/test_model_terms.py
--record``, on an Intel CPU with AVX-512). It is compared within PIN_RTOL of each channel's
range, not bit for bit: XLA's float64 code differs in its last bits between CPUs (FMA
contraction, vector width, its own vectorised transcendentals), and the closed loop through a
rotor failure carries those differences on. Measured on a 2-core AMD EPYC (AVX2 only) against
the pin: 3.6e-15 of the range in the open loop, 7.2e-11 in the closed loop's body rates (for
scale: one ulp of the vehicle's mass moves them by 2.7e-15). PIN_RTOL = 1e-8 is 140× above
that, and any optional term at 1e-3 of a typical value moves a channel by ≥ 2.6e-7 of its
range (moment_coeff_linear; the others ≥ 6.4e-6): ``test_a_leaking_term_fails_the_pin``"""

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
    open_loop = hj.simulate_open_loop(
        V, cmd, 0.01, initial_state=s0, wind=wind, key=jax.random.PRNGKey(3)
    )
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


PIN_RTOL = 1e-8  # of each channel's range: see the module docstring
# Typical magnitudes of the optional terms (docs/physics.md §2–§4); a leak is one at 1e-3 of it.
TYPICAL = {
    "inflow_drag_coeff": 7.5e-7,
    "thrust_coeff_linear": -5e-6,
    "moment_coeff_linear": 3e-8,
    "motor_quadratic_up": 1e-3,
    "motor_quadratic_down": 1e-3,
    "motor_spin_down_ratio": 0.5,
}


def _pin_gap(flights: dict) -> dict:
    """{channel: largest difference from the pin / the channel's range}."""
    pin = np.load(PIN)
    gaps = {}
    for key, value in flights.items():
        if key == "closed_roll_rms":  # windows not flown: NaN now, 0.0 when the pin was made
            value = np.where(np.isnan(value), 0.0, value)
        scale = max(float(np.max(np.abs(pin[key]))), 1e-300)
        gaps[key] = float(np.max(np.abs(value - pin[key]))) / scale
    return gaps


def test_optional_terms_off_keep_the_pinned_numbers():
    flights = _pinned_flights()
    # The 12 s closed loop flies no 20–30 s or 30–50 s window: NaN since windows that were not
    # flown stopped reading 0.0 (the pin was recorded before), the flown ones unchanged.
    roll = flights["closed_roll_rms"]
    assert np.isnan(roll[3:]).all() and not np.isnan(roll[:3]).any()
    gaps = _pin_gap(flights)
    assert all(gap < PIN_RTOL for gap in gaps.values()), gaps  # a NaN gap fails too


@pytest.mark.parametrize("name", list(TYPICAL))
def test_a_leaking_term_fails_the_pin(name, monkeypatch):
    """The pin still catches an optional term that leaks into the default model, each at 1e-3
    of its typical value (a deliberately broken model)."""
    value = TYPICAL[name] * 1e-3
    if name == "motor_spin_down_ratio":  # off is a ratio of 1
        value = 1.0 + (TYPICAL[name] - 1.0) * 1e-3
    monkeypatch.setattr(sys.modules[__name__], "V", V.replace(**{name: value}))
    assert max(_pin_gap(_pinned_flights()).values()) > 10 * PIN_RTOL


def _derivative(vehicle, speed, target=None, velocity=(0.0, 0.0, 0.0), body_rates=(0.0, 0.0, 0.0)):
    speed = jnp.asarray(speed, float)
    s = hj.initial_state(vehicle, velocity=velocity, body_rates=body_rates, rotor_speed=speed)
    target = speed if target is None else jnp.asarray(target, float)
    return hj.state_derivative(s, vehicle, target, jnp.zeros(3))


def test_asymmetric_and_quadratic_motor():
    v = V.replace(motor_spin_down_ratio=0.5, motor_quadratic_up=1e-3, motor_quadratic_down=2e-3)
    speed = np.array([500.0, 500.0, -500.0, -500.0, 0.0, 500.0])
    target = np.array([600.0, 400.0, -600.0, -400.0, 100.0, -100.0])
    rate = np.asarray(_derivative(v, speed, target).rotor_speed)
    up, down = (20.0, 1e-3), (10.0, 2e-3)
    expected = []
    for c, w, (lam, kap) in zip(target, speed, [up, down, up, down, up, down]):
        expected.append(lam * (c - w) + kap * (c * abs(c) - w * abs(w)))
    np.testing.assert_allclose(rate, expected, rtol=1e-12)
    # Odd symmetry: a reversed rotor's motor is the mirror image of a forward one.
    assert rate[2] == pytest.approx(-rate[0]) and rate[3] == pytest.approx(-rate[1])


def test_linear_curve_terms_hover_and_torque():
    v = V.replace(thrust_coeff_linear=-2e-4, moment_coeff_linear=3e-6)
    hover = float(v.hover_rotor_speed())
    assert hover > float(V.hover_rotor_speed())  # the negative linear term costs speed
    d = _derivative(v, np.full(6, hover))
    assert abs(float(d.velocity[2])) < 1e-12  # the full curve carries the weight
    assert float(v.thrust_to_weight()) == pytest.approx(
        6 * (v.thrust_coeff * 937.0**2 - 2e-4 * 937.0) / (v.mass * v.gravity)
    )
    one = np.zeros(6)
    one[0] = 500.0
    base = float(_derivative(V.without_drag(), one).body_rates[2])
    curve = float(_derivative(v.without_drag(), one).body_rates[2])
    assert (curve - base) * V.inertia[2] == pytest.approx(3e-6 * 500.0, rel=1e-9)


def test_inflow_drag_opposes_the_axial_airspeed_at_each_hub():
    v = V.without_drag().replace(inflow_drag_coeff=5e-5, gravity=0.0)
    speed = np.full(6, 400.0)
    base = _derivative(V.without_drag().replace(gravity=0.0), speed, velocity=(0.0, 0.0, 2.0))
    climbing = _derivative(v, speed, velocity=(0.0, 0.0, 2.0))
    force = (float(climbing.velocity[2]) - float(base.velocity[2])) * v.mass
    assert force == pytest.approx(-6 * 5e-5 * 400.0 * 2.0, rel=1e-9)
    # Rolling: hubs on +y move up, those on −y down; the drag rolls back against p.
    rolling = _derivative(v, speed, body_rates=(1.0, 0.0, 0.0))
    still = _derivative(V.without_drag().replace(gravity=0.0), speed, body_rates=(1.0, 0.0, 0.0))
    pos = np.asarray(v.rotor_positions())
    expected = -5e-5 * 400.0 * np.sum(pos[:, 1] ** 2) / v.inertia[0]
    assert float(rolling.body_rates[0] - still.body_rates[0]) == pytest.approx(expected, rel=1e-9)


def test_acai_sees_the_full_thrust_curve():
    from hexajax.analysis import acai_arguments

    weak = V.replace(thrust_coeff_linear=-2e-3)
    args = acai_arguments(weak)
    assert args["max_rotor_thrust"] == pytest.approx(float(weak.max_rotor_thrust()))
    assert acai_arguments(V)["max_rotor_thrust"] == float(V.thrust_coeff * V.rotor_speed_max**2)


def test_without_drag_switches_the_inflow_drag_off_too():
    assert float(V.replace(inflow_drag_coeff=1e-6).without_drag().inflow_drag_coeff) == 0.0


def test_vehicle_table_reads_the_optional_terms_and_refuses_a_motor_that_cannot_slow():
    from hexajax.config import ConfigError, check_resolved, read_vehicle, vehicle_table

    table = {
        "motor_spin_down_ratio": 0.5,
        "inflow_drag_coeff": 7.5e-7,
        "thrust_coeff_linear": -5e-6,
        "motor_quadratic_down": 2e-3,
    }
    v = read_vehicle({"vehicle": table})
    assert float(v.motor_spin_down_ratio) == 0.5 and float(v.inflow_drag_coeff) == 7.5e-7
    assert vehicle_table(read_vehicle({"vehicle": vehicle_table(v)})) == vehicle_table(v)
    with pytest.raises(ConfigError, match="motor_spin_down_ratio"):
        read_vehicle({"vehicle": {"motor_spin_down_ratio": 0.0}})
    with pytest.raises(ConfigError, match="thrust_coeff_linear: must be"):
        read_vehicle({"vehicle": {"thrust_coeff_linear": 5.0}})
    with pytest.raises(ConfigError, match="no thrust at rotor_speed_max"):
        read_vehicle({"vehicle": {"thrust_coeff_linear": -0.5}})
    fast = read_vehicle({"vehicle": {"motor_quadratic_up": 0.5}})  # 20 + 0.5·2·937 1/s
    with pytest.raises(ConfigError, match="fastest rate 957"):
        check_resolved(fast, 0.01)


if __name__ == "__main__" and "--record" in sys.argv:
    jax.config.update("jax_enable_x64", True)
    np.savez(PIN, jax_version=np.array(jax.__version__), **_pinned_flights())
    print(f"wrote {PIN}")
