"""Batch tuning: K variants in one vmapped run equal K separate runs; resume; the CLI's outputs.

The tiny config of tests/test_tuning.py (2 s flights, 2/1/1 members): the separate runs share
its compiled gradient; the batched step compiles once for the module.
"""

import json
import re

import jax
import numpy as np
import pandas as pd
import pytest
from test_tuning import TINY, _toml, assert_states_equal

from hexajax.cli import main
from hexajax.errors import ConfigError
from tuning import batch, config, run, variants

ROWS = "name,mass,inertia_xx\nlight,1.3,0.03\nheavy,1.8,\n"


@pytest.fixture(scope="module")
def tiny_batch(tmp_path_factory):
    path = tmp_path_factory.mktemp("variants") / "v.csv"
    path.write_text(ROWS)
    cfg = config.build(TINY)
    rows, vehicles = variants.read(path)
    return cfg, rows, vehicles, batch.build(cfg, rows, vehicles)


def test_variants_are_read_as_vehicle_tables(tiny_batch):
    _, rows, vehicles, _ = tiny_batch
    assert list(rows["name"]) == ["light", "heavy"]
    assert [float(v.mass) for v in vehicles] == [1.3, 1.8]
    default = config.build(TINY).vehicle
    np.testing.assert_allclose(vehicles[0].inertia, [0.03, *np.asarray(default.inertia)[1:]])
    np.testing.assert_allclose(vehicles[1].inertia, default.inertia)  # empty cell: the base


def test_thrust_to_weight_sets_the_rotor_limit(tmp_path):
    path = tmp_path / "v.toml"
    path.write_text("[[variant]]\nname = 'tw2'\nthrust_to_weight = 2.0\nmass = 1.6\n")
    _, (v,) = variants.read(path)
    thrust = v.n_rotors * float(v.thrust_coeff) * float(v.rotor_speed_max) ** 2
    assert thrust == pytest.approx(2.0 * 1.6 * float(v.gravity))


def test_toml_variants_survive_the_resume_round_trip(tmp_path):
    """batch.json keeps the types a TOML file gave (lists, booleans, digit-only names)."""
    path = tmp_path / "v.toml"
    path.write_text(
        '[[variant]]\nname = "001"\ninertia = [0.03, 0.04, 0.09]\n'
        '[[variant]]\nname = "nodrag"\ndrag = false\nlayout = "PPNNPN"\n'
    )
    rows, vehicles = variants.read(path)
    kept = tmp_path / "batch.json"
    kept.write_text(json.dumps(variants.records(rows)))
    rows2, vehicles2 = variants.read(kept)
    assert list(rows2["name"]) == ["001", "nodrag"]
    for a, b in zip(vehicles, vehicles2):
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):  # parsed numbers: exact
            np.testing.assert_array_equal(x, y)
    assert float(vehicles[1].body_drag_coeff) == 0.0


@pytest.mark.parametrize(
    "text, message",
    [
        ("name,mass\n001,1_5\n", "vehicle.mass"),  # no Python-style digit separators
        ("name,mass\na,1.5,7\n", "row 1: 3 cells for 2 columns"),
        ("name,mass,mass\na,1.5,1.6\n", "column 'mass' appears twice"),
        ("name, mass\na, 1.5\nb, 1.5\nb, 1.6\n", "variant names repeated: b"),
    ],
)
def test_bad_csv_cells_are_named(tmp_path, text, message):
    path = tmp_path / "v.csv"
    path.write_text(text)
    with pytest.raises(ConfigError, match=re.escape(message)):
        variants.read(path)


def test_a_variant_that_breaks_the_config_is_named(tmp_path):
    path = tmp_path / "v.csv"
    path.write_text("name,motor_bandwidth\nok,20\nfast,400\n")
    rows, vehicles = variants.read(path)
    with pytest.raises(ConfigError, match=r"--batch: row 2 \(fast\): vehicle.motor_bandwidth"):
        batch.configs(config.build(TINY), vehicles, list(rows["name"]))


def test_a_batch_of_fdi_tunes_says_it_runs_no_detector_stage(tmp_path, capsys):
    path = tmp_path / "v.csv"
    path.write_text("name,mass\na,1.5\nb,1.6\n")
    rows, vehicles = variants.read(path)
    fdi = dict(TINY, controller="tdc+fdi")
    for cfg, said in ((fdi, True), (TINY, False), (dict(fdi, detector={"generations": 0}), False)):
        batch.configs(config.build(cfg), vehicles, list(rows["name"]))
        err = capsys.readouterr().err
        assert ("a batch runs no detector stage; each variant keeps the outer.fdi.*" in err) == said


def test_batch_equals_separate_runs(tiny_batch, tmp_path):
    cfg, _, vehicles, b = tiny_batch
    state, meta = batch.search(b, tmp_path / "batch", progress=False)
    for k, vehicle in enumerate(vehicles):
        single = run.setup(config.build(TINY, vehicle=vehicle))
        s, m = run.search(single, tmp_path / f"single{k}", progress=False)
        np.testing.assert_allclose(state["selected_z"][k], s["selected_z"], rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(state["search"].z[k], s["search"].z, rtol=1e-7, atol=1e-9)
        assert meta["best_val"][k] == pytest.approx(m["best_val"], rel=1e-9)
        train = [r["train_cost"][k] for r in meta["history"][1:]]
        np.testing.assert_allclose(train, [r["train_cost"] for r in m["history"][1:]], rtol=1e-9)
    assert not np.allclose(state["selected_z"][0], state["selected_z"][1])  # variants differ


def test_batch_resume_equals_an_uninterrupted_run(tiny_batch, tmp_path):
    *_, b = tiny_batch
    whole, _ = batch.search(b, tmp_path / "whole", progress=False)
    batch.search(b, tmp_path / "split", progress=False, stop_after=2)
    part, meta = batch.search(b, tmp_path / "split", resume=True, progress=False)
    assert meta["step"] == TINY["optimizer"]["iterations"]
    assert_states_equal(part, whole)  # the same compiled functions on the same inputs: exact


def test_batch_cmaes_equals_separate_runs(tiny_batch, tmp_path):
    """A batch is vmap of the method's step, CMA-ES's too: each variant's populations (its
    PRNG key, the single run's seed) and distribution are those of its single run."""
    _, rows, vehicles, _ = tiny_batch
    b = batch.build(config.build(TINY, method="cmaes"), rows, vehicles)
    state, meta = batch.search(b, tmp_path / "batch", progress=False)
    assert meta["method"] == "cmaes" and meta["step"] == 2  # the gradient run's rollout budget
    for k, vehicle in enumerate(vehicles):
        single = run.setup(config.build(TINY, method="cmaes", vehicle=vehicle))
        s, m = run.search(single, tmp_path / f"single{k}", progress=False)
        np.testing.assert_allclose(state["selected_z"][k], s["selected_z"], rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(state["search"].cma.cov[k], s["search"].cma.cov, rtol=1e-7)
        train = [r["train_cost"][k] for r in meta["history"][1:]]
        np.testing.assert_allclose(train, [r["train_cost"] for r in m["history"][1:]], rtol=1e-9)


def test_cli_batch_job_writes_one_row_per_variant(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "v.csv").write_text(ROWS)
    (tmp_path / "tiny.toml").write_text(_toml(TINY))
    code = main(
        ["tune", "--config", "tiny.toml", "--batch", "v.csv", "--out", "b", "--no-progress"]
    )
    assert code == 0, capsys.readouterr().err
    frame = pd.read_parquet(tmp_path / "b" / "gains.parquet")
    assert list(frame["name"]) == ["light", "heavy"]
    for col in (
        "tdc.omega_n.roll",
        "tdc.b_hat_inv.pitch",
        "test_cost_start",
        "test_cost_tuned",
        "validation_cost_tuned",
        "test_crashes_tuned",
    ):
        assert frame[col].notna().all(), col
    lo, hi = 0.1 * 0.03, 1.5 * 0.03  # the light variant's own B̂⁻¹ bounds (per inertia)
    assert lo < frame.loc[0, "tdc.b_hat_inv.roll"] < hi
    gains = json.loads((tmp_path / "b" / "gains" / "heavy.json").read_text())
    assert gains["vehicle"]["mass"] == 1.8 and gains["controller"] == "tdc"
    assert (tmp_path / "b" / "gains_vs_field.png").stat().st_size > 0
    assert "| light | 1.3 |" in (tmp_path / "b" / "REPORT.md").read_text()
