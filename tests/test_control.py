"""Controller tests: the discrete TDC stability range in B·B̂⁻¹, and closed-loop tracking."""

import numpy as np
import pytest

import hexajax as hj

V = hj.VehicleParams.default()
DT = 0.01


def _scalar_loop_growth(ratio, delayed_input, accel_filter=False):
    """Pitch TDC on θ̈ = B·a, ȧ = λ(u − a) (hexajax/control/stability.py, no sensor chain)."""
    from hexajax.control.stability import scalar_loop_growth

    return scalar_loop_growth(ratio, delayed_input, accel_filter)


@pytest.mark.parametrize("ratio", [0.2, 1.0, 1.6])
def test_tdc_command_form_is_stable_inside_its_range(ratio):
    assert _scalar_loop_growth(ratio, "command") < 1.0


def test_tdc_command_form_stability_edge():
    ratios = np.arange(1.5, 3.01, 0.1)
    stable = [_scalar_loop_growth(r, "command") < 1.0 for r in ratios]
    edge = ratios[np.argmin(stable)]  # first unstable ratio
    assert not stable[-1] and 1.7 <= edge <= 2.3, edge


def test_indi_form_tolerates_a_much_larger_ratio():
    assert _scalar_loop_growth(5.0, "actuator_model") < 1.0
    assert _scalar_loop_growth(5.0, "command") > 1.0
    assert _scalar_loop_growth(3.0, "actuator_model", accel_filter=True) < 1.0


def test_filtered_acceleration_with_the_command_form_loses_most_of_the_margin():
    # The filtered estimate lags u(t−L): the stable range shrinks to B·B̂⁻¹ ≲ 0.6.
    assert _scalar_loop_growth(0.4, "command", accel_filter=True) < 1.0
    assert _scalar_loop_growth(1.0, "command", accel_filter=True) > 1.0


def test_unknown_delayed_input_is_rejected():
    with pytest.raises(ValueError, match="delayed_input"):
        hj.TDC(hj.TDCGains.paper(V), delayed_input="bogus")


def _step_response(controller):
    sc = hj.Scenario.hover(V, duration=8.0)
    sc = hj.Scenario(
        commands=hj.CommandSchedule(
            np.array([0.0, 1.0]), np.array([[10.0, 0, 0, 0], [10.0, 0.05, 0.05, 0.0]])
        ),
        faults=sc.faults,
        wind=sc.wind,
        initial=sc.initial,
        window_edges=np.array([6.0, 8.0]),
        duration=8.0,
    )
    return hj.simulate(V, controller, sc).metrics


def test_tdc_and_pid_track_a_step_in_hover():
    tdc = _step_response(hj.TDC.paper(V))
    pid = _step_response(hj.PID.paper(V))
    assert not bool(tdc.crashed) and not bool(pid.crashed)
    assert float(tdc.roll_max_abs_deg[1]) < 0.1 and float(tdc.pitch_max_abs_deg[1]) < 0.3
    # The paper's PID gains give time constants of about 2 s (module docstring) and no integral
    # term: the tilt makes the vehicle translate, the rotor H-force at the hubs (above the CG)
    # pushes back, and the PID holds a standing error against it. Measured 1.11°/1.92° roll/pitch
    # 5–7 s after the 2.9° step (0.23°/0.37° with the drag off). Before the rolling moment took
    # its spin-direction sign (docs/physics.md §4) the six moments added to a net moment that
    # happened to help pitch: 1.35°/1.44°.
    assert float(pid.roll_max_abs_deg[1]) < 1.3 and float(pid.pitch_max_abs_deg[1]) < 2.1
    assert float(tdc.altitude_max_dev_m[1]) < 0.05


def test_heading_rate_command_is_continuous_through_the_wrap():
    # A heading error crossing ±π (a spinning vehicle) must not step the yaw-rate demand from
    # +max to −max: with a dead rotor that yaw-moment step leaks into roll and pitch. What is
    # left at the wrap is the floor's ±, a twentieth of the plain law's step.
    from hexajax.control.outer import HEADING_FLOOR, HEADING_TAPER, OuterGains
    from hexajax.control.outer import heading_rate_command as command

    g = OuterGains()
    floor = HEADING_FLOOR * g.yaw_rate_max
    d = 1e-4
    below, above = float(command(g, np.pi - d)), float(command(g, -np.pi + d))
    assert below == pytest.approx(floor, abs=1e-3) and above == pytest.approx(-floor, abs=1e-3)
    assert abs(below - above) <= 0.05 * 2 * (2 * g.yaw_rate_max)
    errors = np.linspace(-3 * np.pi, 3 * np.pi, 20001)
    steps = np.abs(np.diff(np.asarray(command(g, errors))))
    wraps = np.abs(np.diff(np.asarray(hj.rotation.wrap_angle(errors)))) > np.pi
    assert np.max(steps[~wraps]) < 0.01 and np.max(steps[wraps]) <= 2 * floor + 1e-6
    # A commanded 180° turn from rest does not sit at ±π: the floor turns it.
    assert abs(float(command(g, np.pi))) == pytest.approx(floor)
    # Away from the wrap the law is the plain limited P law, with the turn the short way round.
    small = np.array([-0.5, -0.1, 0.1, 0.5, 1.0])
    np.testing.assert_allclose(command(g, small), np.clip(g.yaw_kp * small, -2.0, 2.0), rtol=1e-6)
    assert float(command(g, np.pi - HEADING_TAPER)) == g.yaw_rate_max


def test_optional_hooks_are_declared_protocols():
    """PX4 brings its own heave/yaw loops and allocation; the paper's controllers use the
    shared ones (hexajax.control.protocol)."""
    from hexajax.control import Allocates, AttitudeController, HeaveYaw, make

    px4 = make("px4")
    assert isinstance(px4, HeaveYaw) and isinstance(px4, Allocates)
    for spec in ("tdc", "pid", "indi+fdi"):
        c = make(spec, vehicle=V)
        assert isinstance(c, AttitudeController)
        assert not isinstance(c, HeaveYaw) and not isinstance(c, Allocates)
