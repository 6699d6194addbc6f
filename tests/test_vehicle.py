import math

import jax.numpy as jnp
import numpy as np
import pytest

import hexajax as hj


def test_gamma_matches_eq9_entry_by_entry():
    v = hj.VehicleParams.default()
    b, l, d = v.thrust_coeff, v.arm_length, v.moment_coeff
    s, c = math.sin(math.pi / 3), math.cos(math.pi / 3)
    expected = np.array(
        [
            [b, b, b, b, b, b],
            [0, l * b * s, l * b * s, 0, -l * b * s, -l * b * s],
            [-l * b, -l * b * c, l * b * c, l * b, l * b * c, -l * b * c],
            [d, -d, d, -d, d, -d],
        ]
    )
    np.testing.assert_allclose(hj.effectiveness_matrix(v), expected, rtol=1e-12, atol=1e-18)


def test_default_vehicle_thrust_to_weight_and_hover():
    v = hj.VehicleParams.default()
    assert v.thrust_to_weight() == pytest.approx(3.0, abs=1e-3)
    hover = v.hover_rotor_speed()
    assert 6 * v.thrust_coeff * hover**2 == pytest.approx(v.mass * v.gravity, rel=1e-12)


def test_allocation_then_gamma_returns_the_request_when_unsaturated():
    v = hj.VehicleParams.default()
    alloc = hj.Allocator.for_vehicle(v)
    wrench = jnp.array([16.0, 0.2, -0.15, 0.02])
    cmd, saturated = hj.allocate(alloc, wrench)
    assert not bool(saturated)
    np.testing.assert_allclose(hj.effectiveness_matrix(v) @ cmd**2, wrench, rtol=1e-10, atol=1e-12)


def test_allocation_gives_up_yaw_first():
    v = hj.VehicleParams.default()
    alloc = hj.Allocator.for_vehicle(v)
    wrench = jnp.array([30.0, 0.3, 0.2, 2.0])  # yaw demand far beyond the remaining headroom
    cmd, saturated = hj.allocate(alloc, wrench)
    achieved = hj.effectiveness_matrix(v) @ cmd**2
    assert bool(saturated)
    np.testing.assert_allclose(achieved[:3], wrench[:3], rtol=1e-9)  # thrust, roll, pitch kept
    assert 0.0 <= float(achieved[3]) < float(wrench[3])
    assert float(jnp.max(cmd)) <= v.rotor_speed_max + 1e-9


def test_without_drag_switches_every_aero_term_off():
    v = hj.VehicleParams.default().without_drag()
    assert v.rotor_drag_coeff == v.rolling_moment_coeff == v.body_drag_coeff == 0.0


def test_layouts():
    signs = np.asarray(hj.VehicleParams.default("PPNNPN").spin_signs)
    np.testing.assert_array_equal(signs, [1, 1, -1, -1, 1, -1])
    v = hj.VehicleParams.with_layout([0, 90, 180, 270], [1, -1, 1, -1], mass=1.0)
    assert v.n_rotors == 4
    with pytest.raises(ValueError, match="layout"):
        hj.layout("XYZ")
    with pytest.raises(ValueError, match="spin_signs"):
        hj.custom_layout([0, 90, 180, 270], [1, 2, 1, -1])


def test_the_public_names_are_one_list_that_type_checkers_see_too():
    # __all__, the lazy table and the TYPE_CHECKING imports name the same objects, and each
    # resolves: a name added to one and not the others is an export a type checker cannot see.
    import ast
    import inspect

    import hexajax as hj

    tree = ast.parse(inspect.getsource(hj))
    guarded = next(
        n for n in tree.body if isinstance(n, ast.If) and "TYPE_CHECKING" in ast.unparse(n.test)
    )
    imported = {alias.name: node.module for node in guarded.body for alias in node.names}
    eager = {"LAYOUTS", "custom_layout", "layout"}  # imported at the top of hexajax/__init__.py
    assert imported == {k: v for k, v in hj._EXPORTS.items() if k not in eager}
    assert sorted(hj.__all__) == sorted(hj._EXPORTS) and len(set(hj.__all__)) == len(hj.__all__)
    for name in hj.__all__:
        assert getattr(hj, name) is not None, name


def test_the_flown_vehicle_scales_rotor_thrust_and_motor_lag_and_is_exact_at_one():
    import dataclasses

    from hexajax.scenario import flown_vehicle

    v = hj.VehicleParams.default().replace(motor_quadratic_up=1e-3, thrust_coeff_linear=1e-6)
    s = hj.Scenario.paper(v)
    same = flown_vehicle(v, s)
    for name in ("thrust_coeff", "moment_coeff", "motor_bandwidth", "motor_quadratic_up"):
        assert float(getattr(same, name)) == float(getattr(v, name)), name
    scaled = flown_vehicle(v, dataclasses.replace(s, thrust_scale=1.1, motor_lag_scale=2.0))
    for name in ("thrust_coeff", "thrust_coeff_linear", "moment_coeff", "moment_coeff_linear"):
        assert float(getattr(scaled, name)) == pytest.approx(1.1 * float(getattr(v, name)))
    for name in ("motor_bandwidth", "motor_quadratic_up", "motor_quadratic_down"):
        assert float(getattr(scaled, name)) == pytest.approx(float(getattr(v, name)) / 2.0)
    # the thrust scale is the hover's mass scale inverted (the controllability index's input)
    from hexajax.ensemble import hover_mass_scale

    assert float(hover_mass_scale(1.1, 1.1)) == pytest.approx(1.0)
