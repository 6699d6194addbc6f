"""ACAI: known qualitative results and an independent brute-force check."""

import itertools

import numpy as np
import pytest

from hexajax.analysis import acai, force_effectiveness, hover_acai, min_thrust_to_weight

TOL = 1e-9  # ACAI of a single loss of PNPNPN is 0 in exact arithmetic


def test_healthy_layouts_are_controllable():
    assert hover_acai("PNPNPN") > 0.1
    assert hover_acai("PPNNPN") > 0.1


def test_any_single_loss_of_pnpnpn_loses_full_controllability():
    for i in range(6):
        health = np.ones(6)
        health[i] = 0.0
        assert hover_acai("PNPNPN", health=health) <= TOL
        assert hover_acai("PNPNPN", health=health, yaw=False) > 0.0  # yaw given up: fine


def test_pppnnpn_tolerates_some_single_losses():
    tolerated = [hover_acai("PPNNPN", health=np.eye(6)[i] * -1 + 1) > TOL for i in range(6)]
    assert any(tolerated)


def test_index_decreases_monotonically_with_health():
    values = [hover_acai(health=(1, 1, h, 1, 1, 1)) for h in np.linspace(1.0, 0.0, 11)]
    assert all(b <= a + 1e-12 for a, b in zip(values, values[1:]))


def _brute_force_distance(b_f, f_max, weight, n_dirs=100_000, seed=0):
    """min over sampled unit ξ of h(ξ) − ξᵀG (h: support function of the zonotope), refined by
    sampling ever closer around the best direction. Independent of the facet enumeration."""
    rng = np.random.default_rng(seed)

    def gap(xi):
        xi = xi / np.linalg.norm(xi, axis=1, keepdims=True)
        support = np.sum(np.maximum(xi @ b_f, 0.0) * f_max, axis=1)
        return xi, support - xi[:, 0] * weight

    xi, values = gap(rng.normal(size=(n_dirs, b_f.shape[0])))
    best = xi[np.argmin(values)]
    for radius in (0.05, 0.01, 0.002, 4e-4, 1e-4):
        xi, values = gap(best + radius * rng.normal(size=(20_000, b_f.shape[0])))
        if values.min() < gap(best[None])[1][0]:
            best = xi[np.argmin(values)]
    return float(gap(best[None])[1][0])


@pytest.mark.parametrize("seed", range(4))
def test_agrees_with_dense_sampling_on_random_layouts(seed):
    rng = np.random.default_rng(seed)
    angles = np.sort(rng.uniform(0, 2 * np.pi, 6))
    signs = rng.choice([-1.0, 1.0], 6)
    b_f = force_effectiveness(angles, signs, 0.25, 0.05)[:3]  # yaw given up: 3-D, dense enough
    f_max = rng.uniform(3.0, 7.0, 6)
    exact = acai(b_f, f_max, 15.0)
    sampled = _brute_force_distance(b_f, f_max, 15.0)
    if exact > 0:  # inside: the sampled minimum over directions approaches the distance from above
        assert sampled >= exact - 1e-9
        assert sampled == pytest.approx(exact, rel=1e-3, abs=1e-6)
    else:
        assert sampled < 1e-3


def test_min_thrust_to_weight_for_the_paper_fault_set():
    # Rotors 1 and 3 dead, rotor 4 at 50 %, yaw given up: T/W ≥ 2.4 (docs/physics.md §3).
    tw = min_thrust_to_weight(health=(0, 1, 0, 0.5, 1, 1), yaw=False)
    assert tw == pytest.approx(2.4, rel=1e-4)
    assert min_thrust_to_weight(health=(0, 1, 1, 1, 1, 1), yaw=True) == float("inf")
    assert min_thrust_to_weight() < 1.01  # healthy: hover at T/W just above 1


def test_degenerate_column_choices_are_skipped():
    b_f = force_effectiveness(np.deg2rad(np.arange(6) * 60.0), [1, -1] * 3, 0.2, 0.02)
    combos = list(itertools.combinations(range(6), 3))
    assert np.isfinite(acai(b_f, np.full(6, 5.0), 10.0)) and len(combos) == 20


def test_acai_cli(capsys):
    import json

    from hexajax.cli import main

    assert main(["acai", "--health", "0,1,0,0.5,1,1", "--no-yaw", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["controllable"] and out["min_thrust_to_weight_for_hover"] == pytest.approx(2.4)
    assert main(["acai", "--health", "1,1,0,1,1,1"]) == 0
    assert "NOT controllable" in capsys.readouterr().out
    for bad in (["--health", "1,1,7,1,1,1"], ["--health", "1,1"], ["--mass", "-1"]):
        assert main(["acai", *bad]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and err.startswith("hexajax acai: error: --")
