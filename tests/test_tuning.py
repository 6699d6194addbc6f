"""Tuning: gradients vs finite differences, bounded parametrisation, search, resume, configs.

Runs in float64 (conftest). Ensembles are tiny and flights 2 s long so that every compiled
function is shared across the tests of this module.
"""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from hexajax import fault_sets, tunable
from hexajax.cli import main
from hexajax.errors import ConfigError
from hexajax.vehicle import VehicleParams
from tuning import checkpoint, config, run
from tuning.cmaes import CMAES
from tuning.params import GainSpace, gain_path
from tuning.search import (
    CMAESMethod,
    GradientMethod,
    RandomMethod,
    gradient_step,
    make_optimizer,
)

TINY = {
    "flight": {"duration": 2.0},
    "train": {"faults": ["F1:3", "F2:1:0.5"], "onsets": [1.0], "turbulence": ["light"]},
    "validation": {"faults": ["F1:2"], "onsets": [1.0], "turbulence": ["light"]},
    "test": {"faults": ["F1:5"], "onsets": [1.0], "turbulence": ["moderate"]},
    "optimizer": {"iterations": 4, "eval_every": 2, "checkpoint_every": 1},
    "cmaes": {"popsize": 2},
    "certify_members": 8,  # the tune's own certificate only has to run here (tests/test_certify.py)
}


@pytest.fixture(scope="module")
def problem():
    return run.setup(config.build(TINY))


def _central_difference(f, z, space, h=1e-5):
    flat = np.asarray(space.flatten(z), dtype=float)
    grad = np.zeros_like(flat)
    for i in range(flat.size):
        e = np.zeros_like(flat)
        e[i] = h
        grad[i] = (f(space.unflatten(flat + e)) - f(space.unflatten(flat - e))) / (2 * h)
    return grad


def _objective_value(obj):
    """J(z) through the compiled evaluation (shared with every other evaluation here)."""
    return lambda z: float(obj.evaluate(z)[0])


def test_gradient_matches_finite_differences_at_paper_gains(problem):
    obj, z0 = problem.objectives["train"], problem.z0
    fd = _central_difference(_objective_value(obj), z0, problem.space)
    for mode in ("reverse", "forward"):
        value, grad = obj.value_and_grad(z0, mode)
        g = np.asarray(problem.space.flatten(grad))
        assert np.isfinite(float(value))
        np.testing.assert_allclose(g, fd, rtol=1e-4, atol=1e-6 * np.abs(fd).max())


def test_gradient_matches_finite_differences_near_the_stability_edge():
    """B·B̂⁻¹ = 1.45 / 0.78 = 1.86 (the command-form edge is 1.95–2.0): B̂⁻¹ near its upper
    bound on a vehicle flown with 78 % of the model inertia (same shapes: no recompilation)."""
    inertia = np.asarray(VehicleParams.default().inertia)[:2]
    edge = dict(
        TINY,
        train=dict(TINY["train"], inertia_scale=[0.78]),
        start={"b_hat_inv": list(1.45 * inertia)},
    )
    p = run.setup(config.build(edge))
    obj, z = p.objectives["train"], p.z0
    value, grad = obj.value_and_grad(z, "reverse")
    fd = _central_difference(_objective_value(obj), z, p.space, h=1e-5)
    g = np.asarray(p.space.flatten(grad))
    # Kinks (rotor limits, peak errors) of the oscillating loop limit the agreement: ~1e-5 of
    # the largest component for the tracking terms, ~6e-5 with the motor-activity term (its
    # step-to-step command changes cross the rotor limits many times). A smaller step is
    # noisier, not closer: on an AVX-512 CPU the differences depart from the gradient by
    # 2e-6, 6e-6, 3.6e-5, 1.8e-4 and 2.2e-3 of the largest component at h = 1e-4, 1e-5, 3e-6,
    # 1e-6 and 1e-7 (h = 1e-6 failed there: B̂⁻¹'s roll entry 0.75 % off).
    np.testing.assert_allclose(g, fd, rtol=1e-3, atol=1e-4 * np.abs(fd).max())
    assert np.abs(g[4:]).max() > 1e-3  # B̂⁻¹ matters here


def test_members_flown_in_padded_chunks_equal_one_call():
    """tuning/chunks.py: a split flown in chunks of 2 (the last one padded) gives the member
    costs, metrics and CVaR of one call over the split, members in order."""
    train = dict(TINY["train"], faults=["F1:3", "F2:1:0.5", "F1:5"])
    problem = run.setup(config.build(dict(TINY, train=train, objective={"risk": "cvar"})))
    obj = problem.objectives["train"]
    assert obj.ensemble.size % 2 == 1  # the last chunk is padded
    whole = dataclasses.replace(obj, chunk=0).evaluate(problem.z0)
    chunked = dataclasses.replace(obj, chunk=2).evaluate(problem.z0)
    np.testing.assert_allclose(chunked[0], whole[0], rtol=1e-6)
    np.testing.assert_allclose(chunked[1], whole[1], rtol=1e-6)
    for a, b in zip(jax.tree.leaves(chunked[2]), jax.tree.leaves(whole[2])):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-9)


def test_the_ideal_sensing_comparison_of_the_papers_own_gains_is_one(problem):
    """The tdc start is the paper's TDC: flown on the same ideal draws with the same noise, the
    tuned side and the reference are the same flights (to the round-off of the gains' trip
    through the tuning parametrisation, log and exp); other gains leave the reference as it
    was."""
    from tuning.evaluation import ideal_comparison

    z0 = np.asarray(problem.space.flatten(problem.z0))
    ideal = ideal_comparison(problem, z0, 4)
    assert ideal["members"] == 4 and ideal["controllable"] >= 1
    assert ideal["tuned_median_deg2s"] == pytest.approx(ideal["reference_median_deg2s"], 1e-12)
    assert ideal["ratio"] == pytest.approx(1.0, 1e-12) and ideal["reference_median_deg2s"] > 0
    assert ideal["tuned_crashes"] == ideal["reference_crashes"]
    # other gains: the reference is still the paper's TDC on the same draws, to the bit
    other = ideal_comparison(problem, z0 + 0.3, 4)
    assert other["reference_median_deg2s"] == ideal["reference_median_deg2s"]
    assert other["tuned_median_deg2s"] != ideal["tuned_median_deg2s"]
    assert other["ratio"] == pytest.approx(
        other["reference_median_deg2s"] / other["tuned_median_deg2s"]
    )
    assert ideal_comparison(problem, z0, 0) is None


def test_a_tune_flies_chunks_of_its_training_split_padded_no_larger_than_it_needs():
    """tuning/chunks.size_for: the training split in one call, at least CHUNK_MIN members so a
    large certificate takes few calls, but never past the tune's largest evaluation."""
    from tuning.chunks import CHUNK_MAX, CHUNK_MIN, size_for

    assert size_for(128, 608) == 128
    assert size_for(20, 608) == CHUNK_MIN  # the certificate in 10 calls, not 31
    assert size_for(4, 24) == 24  # a smoke tune is not padded to CHUNK_MIN
    assert size_for(4, 2) == 4
    assert size_for(1000, 2000) == CHUNK_MAX
    assert run.setup(config.build(TINY)).objectives["train"].chunk < CHUNK_MIN


def test_parametrisation_round_trips_and_respects_bounds():
    space = GainSpace.for_vehicle(VehicleParams.default())
    rng = np.random.default_rng(0)
    base = config.build(TINY).start
    for scale in (1.0, 50.0):
        z = space.unflatten(rng.normal(0, scale, space.size))
        gains = space.to_gains(z, base)
        for name in space.names:
            lo, hi = space.bounds(name)
            g = np.asarray(tunable.get(gains, gain_path(name)))
            assert np.all(g >= lo * (1 - 1e-12)) and np.all(g <= hi * (1 + 1e-12))
        if scale == 1.0:
            back = space.flatten(space.from_gains(gains))
            np.testing.assert_allclose(back, space.flatten(z), atol=1e-9)
    with pytest.raises(ValueError, match="free"):
        GainSpace.for_vehicle(VehicleParams.default(), ("omega_n", "gain_that_does_not_exist"))


def test_gains_tuned_to_a_bound_of_their_range_are_named():
    """REPORT.md, summary.json and the command line name a gain the search pressed against a
    bound of its range (within 2 % of its log range), with the range."""
    from tuning.report import edge_note

    space = GainSpace.for_vehicle(VehicleParams.default())
    omega_n, zeta, b_hat_inv = space.names
    lo, hi = space.bounds(omega_n)
    assert space.range_text(omega_n) == f"{lo[0]:.3g}–{hi[0]:.3g}"
    assert " / " in space.range_text(b_hat_inv)  # per axis: scaled by each inertia
    z = {omega_n: jnp.array([6.0, 0.0]), zeta: jnp.array([-6.0, 6.0]), b_hat_inv: jnp.zeros(2)}
    assert space.at_edges(z) == {omega_n: "upper", zeta: "lower and upper"}
    assert space.at_edges({name: jnp.zeros(2) for name in space.names}) == {}
    summary = {"at_edge": {zeta: "lower"}, "tuning_ranges": {zeta: "0.2–2"}}
    assert f"{zeta} (lower bound of 0.2–2)" in edge_note(summary)


def test_a_finished_run_is_resumed_only_by_its_own_config(tmp_path):
    """--resume of a finished run returns its summary.json, checked as an unfinished run's
    checkpoint is (the config that wrote it) and for what the command line prints."""
    from hexajax.errors import OutputError

    (tmp_path / run.CHECKPOINT_DIR).mkdir()
    (tmp_path / run.CHECKPOINT_DIR / "meta.json").write_text('{"fingerprint": "mine"}')
    assert run.finished(tmp_path, "mine", ("baseline",)) is None  # no summary: not finished
    (tmp_path / "summary.json").write_text('{"baseline": 1}')
    assert run.finished(tmp_path, "mine", ("baseline",)) == {"baseline": 1}
    with pytest.raises(OutputError, match="written with a different config"):
        run.finished(tmp_path, "another", ("baseline",))
    with pytest.raises(OutputError, match=r"summary.json lacks verdict .*--force redoes"):
        run.finished(tmp_path, "mine", ("baseline", "verdict"))


def test_non_finite_gradient_leaves_parameters_unchanged():
    opt = make_optimizer("adam", 0.1, 1.0, 10)
    z = {"omega_n": jnp.array([0.3, -0.2])}
    state = opt.init(z)
    for bad_value, bad_grad in ((1.0, np.nan), (np.inf, 0.5)):
        grad = {"omega_n": jnp.array([bad_grad, 0.1])}
        z_new, state_new, ok = gradient_step(opt, state, z, bad_value, grad)
        assert not ok
        np.testing.assert_array_equal(z_new["omega_n"], z["omega_n"])
        for new, old in zip(jax.tree.leaves(state_new), jax.tree.leaves(state)):
            np.testing.assert_array_equal(new, old)
    z_new, _, ok = gradient_step(opt, state, z, 1.0, {"omega_n": jnp.array([1.0, -1.0])})
    assert ok and not np.allclose(z_new["omega_n"], z["omega_n"])
    # the same pure step, vmapped over two variants (tune --batch), one of them non-finite
    zs = {"omega_n": jnp.stack([z["omega_n"]] * 2)}
    grads = {"omega_n": jnp.array([[1.0, -1.0], [np.nan, 0.1]])}
    states = jax.vmap(opt.init)(zs)
    batched = jax.vmap(lambda *a: gradient_step(opt, *a))
    z_b, _, ok_b = batched(states, zs, jnp.array([1.0, 1.0]), grads)
    assert ok_b.tolist() == [True, False]
    np.testing.assert_allclose(z_b["omega_n"][0], z_new["omega_n"], rtol=1e-6)
    np.testing.assert_array_equal(z_b["omega_n"][1], z["omega_n"])


def test_tiny_run_lowers_the_training_cost(problem, tmp_path):
    state, meta = run.search(problem, tmp_path, progress=False)
    costs = [r["train_cost"] for r in meta["history"] if r["train_cost"] is not None]
    final = float(problem.objectives["train"](problem.space.unflatten(state["search"].z)))
    assert final < costs[0]
    assert meta["rollouts"] == 4 * problem.ensembles["train"].size


@pytest.mark.parametrize("method", ["adam", "cmaes", "cmaes-float32"])
def test_resume_equals_an_uninterrupted_run(tmp_path, method):
    """``cmaes-float32``: as the CLI runs (the suite runs float64), where a checkpoint read back
    as NumPy arrays once made the resumed CMA-ES steps drift in the last bits."""
    with jax.enable_x64(not method.endswith("float32")):
        _resume_equals_an_uninterrupted_run(tmp_path, method.split("-")[0])


def _resume_equals_an_uninterrupted_run(tmp_path, method):
    cfg = config.build(TINY, method=method)
    p = run.setup(cfg)
    whole, meta_whole = run.search(p, tmp_path / "whole", progress=False)
    assert meta_whole["step"] == 4 if method == "adam" else 2  # equal rollout budgets
    half = meta_whole["step"] // 2
    run.search(p, tmp_path / "split", progress=False, stop_after=half)
    assert checkpoint.load(tmp_path / "split" / run.CHECKPOINT_DIR)[1]["step"] == half
    part, meta_part = run.search(p, tmp_path / "split", resume=True, progress=False)
    assert meta_part["step"] == meta_whole["step"]
    # The same compiled functions on the same inputs (deterministic on any CPU): a resume is
    # exact, as the README promises.
    assert_states_equal(part, whole)
    strip = [{k: v for k, v in r.items() if k != "wall_s"} for r in meta_whole["history"]]
    assert strip == [{k: v for k, v in r.items() if k != "wall_s"} for r in meta_part["history"]]


def assert_states_equal(part, whole):
    """Two search states (pytrees) equal leaf by leaf, bit for bit, each named by its path."""
    for (path, a), b in zip(
        jax.tree_util.tree_flatten_with_path(part)[0], jax.tree.leaves(whole), strict=True
    ):
        np.testing.assert_array_equal(a, b, err_msg=jax.tree_util.keystr(path))


def test_cmaes_minimises_a_rotated_ellipsoid():
    """In float32, as a tune runs it: from f = 4·tr(H) ≈ 4,000 to below 1e-8."""
    q, _ = np.linalg.qr(np.random.default_rng(1).normal(size=(6, 6)))
    h = jnp.asarray(q @ np.diag(np.logspace(0, 3, 6)) @ q.T, jnp.float32)
    es = CMAES(6)
    ask, tell = jax.jit(es.ask), jax.jit(es.tell)
    s, key = es.init(jnp.full(6, 2.0), 1.0), jax.random.PRNGKey(1)
    for i in range(300):
        x = ask(s, jax.random.fold_in(key, i))
        s = tell(s, x, jnp.einsum("ij,jk,ik->i", x, h, x))
    assert float(s.mean @ h @ s.mean) < 1e-8


def _quadratic_methods():
    """Every search method on the four coordinates of omega_n and tau ([roll, pitch] each),
    with the evaluation each is given: a quadratic bowl at z = 0.5."""
    space = GainSpace.for_vehicle(VehicleParams.default(), ("omega_n", "tau"))

    def cost(z):
        return sum(jnp.sum(jnp.square(v - 0.5), axis=-1) for v in z.values())

    gradient = jax.value_and_grad(cost)
    methods = (
        GradientMethod(space, make_optimizer("adam", 0.1, 1.0, 10)),
        CMAESMethod(space, 0.5, 4),
        RandomMethod(space, 4),
    )
    return space, [(m, gradient if m.evaluates == "gradient" else cost) for m in methods]


@pytest.mark.parametrize("index", [0, 1, 2], ids=["adam", "cmaes", "random"])
def test_search_steps_are_pure_and_vmap_to_separate_runs(index):
    """A method is (init, step) on a state pytree: its step jitted equals it eager, vmapped
    over two starts equals two separate runs (a --batch tune is vmap(step)), and it lowers
    the cost."""
    space, methods = _quadratic_methods()
    method, evaluate = methods[index]
    starts = jnp.array([[-2.0] * space.size, [-1.0] * space.size])
    key = jax.random.PRNGKey(3)
    step = jax.jit(lambda s: method.step(s, evaluate))
    batched = jax.jit(jax.vmap(lambda s: method.step(s, evaluate)))
    singles = [method.init(z0, key) for z0 in starts]
    states = jax.vmap(method.init, in_axes=(0, None))(starts, key)
    for _ in range(6):
        states, info = batched(states)
        for k in range(2):
            eager, _ = method.step(singles[k], evaluate)
            singles[k], _ = step(singles[k])
            for a, b, c in zip(*(jax.tree.leaves(t) for t in (singles[k], eager, states))):
                np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)
                np.testing.assert_allclose(a, c[k], rtol=1e-6, atol=1e-7)
    for k in range(2):
        assert cost_of(space, method.current(singles[k])) < cost_of(space, starts[k])


def cost_of(space, flat):
    return float(sum(jnp.sum(jnp.square(v - 0.5)) for v in space.unflatten(flat).values()))


def test_fault_strings():
    assert fault_sets.parse("F1:3") == [
        dict(motor=3, alpha=0.0, offset=0.0, reversed=False, rate=np.inf)
    ]
    two = fault_sets.to_faults("F1:3+F2:4:0.5:incipient", onset=2.0, spacing=1.5, size=3)
    assert list(np.asarray(two.onset)) == [2.0, 3.5, np.inf]
    assert list(np.asarray(two.motor)) == [2, 3, 0]
    np.testing.assert_allclose(
        fault_sets.final_health("F2:4:0.5+F3:2:-0.1"), [1, 0.9, 1, 0.5, 1, 1]
    )
    assert len(fault_sets.double()) == 15 and len(set(fault_sets.double())) == 15
    for bad in ("F1:7", "F5:1", "F2:1", "F2:1:1.5", "F1", ""):
        with pytest.raises(fault_sets.FaultSpecError):
            fault_sets.parse(bad)


@pytest.mark.parametrize(
    "cfg, key",
    [
        ({"preset": "fast"}, "preset"),
        ({"train": {"faults": []}}, "train.faults"),
        ({"validation": {"onsets": []}}, "validation.onsets"),
        ({"weights": {"crash": -1.0}}, "weights.crash"),
        ({"free": ["omega_n", "kp"]}, "free"),
        ({"train": {"faults": ["F1:7"]}}, "train.faults"),
        ({"optimizer": {"name": "lbfgsb"}}, "optimizer.name"),
        ({"method": "newton"}, "method"),
        ({"start": {"zeta": [5.0, 0.9]}}, "start.zeta"),
        ({"test": {"turbulence": ["hurricane"]}}, "test.turbulence"),
        ({"bogus": 1}, "config"),
    ],
)
def test_bad_configs_are_one_line_errors(cfg, key, tmp_path, capsys):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        config.build(cfg)
    path = tmp_path / "bad.toml"
    path.write_text(_toml(cfg))
    assert main(["tune", "--config", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and key.split(".")[0] in err
    assert not (tmp_path / "o").exists()


def _toml(cfg: dict) -> str:
    top = [f"{k} = {json.dumps(v)}" for k, v in cfg.items() if not isinstance(v, dict)]
    tables = [
        f"[{k}]\n" + "\n".join(f"{a} = {json.dumps(b)}" for a, b in v.items())
        for k, v in cfg.items()
        if isinstance(v, dict)
    ]
    return "\n".join(top + tables) + "\n"


def test_cli_tune_writes_every_output_and_gains_fly(tmp_path, capsys):
    path = tmp_path / "tiny.toml"
    path.write_text(_toml(dict(TINY, vehicle={"mass": 1.6})))  # a user's own vehicle
    out = tmp_path / "run"
    assert main(["tune", "--config", str(path), "--out", str(out), "--no-progress"]) == 0
    names = (
        "gains.json",
        "history.csv",
        "summary.json",
        "REPORT.md",
        "scenarios.csv",
        "cost_curves.png",
        "held_out_case.png",
        "per_scenario.png",
        "config.json",
    )
    for name in names:
        assert (out / name).exists(), name
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["baseline"]) == {"train_cost", "val_cost", "test_cost"}
    free = {"tdc.omega_n", "tdc.zeta", "tdc.b_hat_inv"}
    assert set(summary["tuning_ranges"]) == free >= set(summary["at_edge"])
    report = (out / "REPORT.md").read_text()
    assert "| gain | start | tuned | tuning range |" in report
    ideal = summary["ideal_sensing"]  # ideal_members capped at certify_members (8)
    assert ideal["members"] == 8 and ideal["reference"] == "the paper's TDC"
    ratio = ideal["reference_median_deg2s"] / ideal["tuned_median_deg2s"]
    assert ideal["ratio"] == pytest.approx(ratio) and f"**×{ratio:.2f}**" in report
    assert summary["rollouts"] == 4 * 2 and summary["method"] == "adam"
    history = pd.read_csv(out / "history.csv")
    assert list(history.columns) == [
        "step",
        "rollouts",
        "train_cost",
        "val_cost",
        "grad_norm",
        "wall_s",
    ]
    gains = json.loads((out / "gains.json").read_text())
    assert gains["tuned"]["omega_n"]["unit"] == "rad/s"
    assert gains["vehicle"]["mass"] == 1.6  # what the gains were tuned for
    # an existing run is never overwritten silently; --resume needs --out
    assert main(["tune", "--config", str(path), "--out", str(out)]) == 2
    assert main(["tune", "--resume"]) == 2
    assert main(["tune", "--out", str(out), "--resume", "--seed", "3"]) == 2
    capsys.readouterr()
    written = (out / "REPORT.md").stat().st_mtime_ns
    assert main(["tune", "--out", str(out), "--resume", "--no-progress"]) == 0  # finished:
    said = capsys.readouterr()  # its results again, nothing redone
    assert "is finished (summary.json); nothing to resume" in said.err
    assert "test cost" in said.out and (out / "REPORT.md").stat().st_mtime_ns == written
    sim = tmp_path / "sim"
    argv = ["simulate", "--duration", "1", "--gains", str(out / "gains.json"), "--out", str(sim)]
    assert main(argv) == 0
    assert (sim / "metrics.json").exists()
    # flown on the default vehicle, gains tuned for the 1.6 kg one: one warning line
    assert "warning: --gains:" in capsys.readouterr().err
    assert json.loads((sim / "metrics.json").read_text())["vehicle"]["mass"] == 1.53
    bad = tmp_path / "bad.json"
    bad.write_text('{"tuned": {"omega_n": {"roll": -1, "pitch": 2}}}')
    assert (
        main(["simulate", "--duration", "1", "--gains", str(bad), "--out", str(tmp_path / "x")])
        == 2
    )
    assert "omega_n" in capsys.readouterr().err


def test_training_with_sensors_adds_the_prefilter_and_gyro_cutoff_to_the_default_free_gains():
    cutoff = "sensors.gyro_cutoff_hz"
    noisy = config.build(dict(TINY, sensors="typical")).free
    assert noisy == ("tdc.omega_n", "tdc.zeta", "tdc.b_hat_inv", "tdc.tau", cutoff)
    pid = config.build(dict(TINY, sensors="harsh", controller="pid")).free
    assert cutoff in pid and not any(g.endswith(".tau") for g in pid)  # the PID has no τ
    assert config.build(TINY).free == ("tdc.omega_n", "tdc.zeta", "tdc.b_hat_inv")  # ideal
    given = config.build(dict(TINY, sensors="typical", free=["omega_n"]))
    assert given.free == ("tdc.omega_n",)  # a user's list is the list


def test_an_envelope_tune_is_held_to_level1_damping_unless_told_otherwise():
    built = config.build(sensors="typical", controller="indi")  # the README's robust tune
    robust = built.weights
    assert (robust.overshoot, robust.max_overshoot_pct) == (10.0, config.LEVEL1_OVERSHOOT_PCT)
    # recorded as resolved: a run checkpointed under other defaults resumes as another config
    assert built.raw["weights"]["overshoot"] == 10.0
    assert built.raw["objective"]["max_overshoot_pct"] == config.LEVEL1_OVERSHOOT_PCT
    assert config.LEVEL1_OVERSHOOT_PCT == 30.9
    plain = config.build(TINY).weights  # the paper's problem: no bound
    assert (plain.overshoot, plain.max_overshoot_pct) == (0.0, 0.0)
    off = config.build({"envelope": {}, "objective": {"max_overshoot_pct": 0}}).weights
    assert off.max_overshoot_pct == 0.0
    mine = config.build({"envelope": {}, "weights": {"overshoot": 4}}).weights
    assert (mine.overshoot, mine.max_overshoot_pct) == (4.0, 30.9)
    with pytest.raises(
        ConfigError, match=r"^objective.max_overshoot_pct: must be >= 0.0 and <= 100"
    ):
        config.build({"objective": {"max_overshoot_pct": 150}})


def test_an_overshoot_bound_on_onsets_that_hide_the_overshoot_is_said_once():
    """The cost reads a member's overshoot before its fault: onsets before the roll step's
    peak (1.5 s) or after the pitch reversal (0.55 × the flight) get one warning naming them."""
    import warnings

    short = {
        "sensors": "typical",
        "flight": {"duration": 4.0},
        "envelope": {"onset_s": [1.0, 2.0], "train": 2, "validation": 2, "test": 2},
    }
    with pytest.warns(UserWarning, match=r"start at 1–2 s, .* from onsets of 1.5 to 2.2 s") as w:
        config.build(short)
    assert sum("max_overshoot_pct" in str(x.message) for x in w) == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        config.build(dict(short, envelope=dict(short["envelope"], onset_s=[1.5, 2.0])))
        config.build(dict(short, objective={"max_overshoot_pct": 0.0}))  # no bound: no term
        config.build({"sensors": "typical"})  # the default envelope: 1.5–2.5 s of 6 s


def test_noise_aware_tune_tunes_a_sensor_gain_and_reports_activity(tmp_path):
    """Sensors as split axes (test adds harsh), a free gyro cutoff, the activity metrics and
    the step response in the report; CMA-ES (evaluations only: one compile)."""
    cfg = dict(
        TINY,
        method="cmaes",
        sensors="typical",
        free=["b_hat_inv", "gyro_cutoff_hz"],
        optimizer=dict(TINY["optimizer"], iterations=2),
    )
    parsed = config.build(cfg)
    assert parsed.splits["train"].sensors == ("typical",)
    assert parsed.splits["test"].sensors == ("typical", "harsh")
    assert parsed.start.b_hat_inv[0] == pytest.approx(0.2 * VehicleParams.default().inertia[0])
    assert parsed.sensor_start == {"sensors.gyro_cutoff_hz": 30.0}
    space = GainSpace.for_vehicle(VehicleParams.default(), parsed.free)
    assert space.size == 3
    z = space.from_gains(parsed.start, parsed.sensor_start)
    assert space.sensor_values(z)["sensors.gyro_cutoff_hz"] == pytest.approx(30.0)
    out = tmp_path / "run"
    summary = run.tune(parsed, out, progress=False)
    frame = pd.read_csv(out / "scenarios.csv")
    assert set(frame[frame["split"] == "test"]["sensors"]) == {"typical", "harsh"}
    assert {"motor_activity_start", "motor_activity_tuned", "tracking_deg2s_tuned"} <= set(frame)
    gains = json.loads((out / "gains.json").read_text())
    assert 5.0 < gains["sensors"]["tuned"]["gyro_cutoff_hz"] < 45.0
    flights = summary["test_flights"]
    assert flights["start"]["motor_activity"] > 0 and flights["tuned"]["estimate_error_deg"] > 0
    handling = summary["handling"]
    for tag in ("start", "tuned"):
        for axis in ("roll", "pitch"):
            m = handling[tag][axis]
            assert 0.0 < m["rise_s"] < 4.0 and 0.3 < m["bandwidth_rad_s"] < 60.0, (tag, axis, m)
    assert gains["handling"]["tuned"] == handling["tuned"]
    assert handling["tuned"]["sensor_noise"] is False  # the handling flight is quiet
    assert "| tuned | pitch |" in (out / "REPORT.md").read_text()
    assert "| sensors.gyro_cutoff_hz |" in (out / "REPORT.md").read_text()


MINMAX = dict(
    TINY,
    envelope={
        "faults": ["F1:3", "F2:1:0.5"],
        "sensors": ["ideal"],
        "onset_s": [0.8, 1.0],
        "train": 3,
        "validation": 2,
        "test": 2,
        "corners": False,
    },
    adversarial={"members": 2, "every": 2, "starts": 3, "steps": 1},
)


def test_minmax_rounds_fill_the_slots_with_worst_cases_and_resume_exactly(tmp_path):
    from tuning import envelope, minmax

    p = run.setup(config.build(MINMAX))
    whole, meta = run.search(p, tmp_path / "whole", progress=False)
    rounds = meta["adversarial"]["rounds"]
    assert [r["step"] for r in rounds] == [0, 2]  # before the first step, then every 2
    slots = pd.DataFrame(meta["adversarial"]["slots"])
    assert len(slots) == 2 and set(slots["stream"]) == {minmax.stream(1)}
    env = p.cfg.envelope.envelope
    for name, (lo, hi) in env.ranges().items():
        assert slots[name].between(lo - 1e-9, hi + 1e-9).all(), name
    # The rollouts count the slots: 3 draws + 2 worst cases per step.
    assert meta["rollouts"] == 4 * (3 + 2)
    run.search(p, tmp_path / "split", progress=False, stop_after=3)  # past the second round
    part, meta_part = run.search(p, tmp_path / "split", resume=True, progress=False)
    # The same compiled functions on the same inputs (deterministic on any CPU): a resume is
    # exact, as the README promises.
    assert_states_equal(part, whole)
    assert meta_part["adversarial"] == meta["adversarial"]
    assert envelope.draw(env, 3, 0, 0)["faults"].isin(env.faults).all()


def test_worst_cases_put_crashes_first_and_skip_what_hover_cannot_survive():
    from tuning import minmax

    found = pd.DataFrame(
        {
            "cost": [5.0, 9.0, 1.0, 7.0],
            "crashed": [False, False, True, True],
            "feasible": [True, True, True, False],
        }
    )
    assert list(minmax.worst_cases(found, 2)["cost"]) == [1.0, 9.0]
    assert list(minmax.worst_cases(found, 4)["cost"]) == [1.0, 9.0, 5.0, 1.0]  # repeats
    assert minmax.worst_cases(found[found["crashed"] & ~found["feasible"]], 2) is None


def test_adversarial_needs_an_envelope():
    with pytest.raises(ConfigError, match="adversarial: the worst cases"):
        config.build(dict(TINY, adversarial={"members": 2}))
    with pytest.raises(ConfigError, match=r"adversarial\.members"):
        config.build(dict(MINMAX, adversarial={"members": 5, "starts": 3}))


def test_train_corners_put_the_envelopes_extremes_into_the_training_split():
    from hexajax.errors import ConfigError
    from tuning import config as tune_config

    base = {"sensors": "typical", "envelope": {"train": 8, "validation": 4, "test": 8}}
    cornered = tune_config.build(base)  # the default
    plain = tune_config.build({**base, "envelope": {**base["envelope"], "train_corners": False}})
    extra = cornered.splits["train"].size - plain.splits["train"].size
    assert extra == cornered.splits["test"].size - 8 > 0
    assert cornered.raw["envelope"]["train_corners"] is True
    assert plain.raw["envelope"]["train_corners"] is False
    # corners = false flies no corner anywhere, training included
    bare = tune_config.build({**base, "envelope": {**base["envelope"], "corners": False}})
    assert bare.splits["train"].size == 8 and bare.splits["test"].size == 8
    with pytest.raises(ConfigError, match="envelope.train_corners: expected true or false"):
        tune_config.build({**base, "envelope": {"train_corners": 1}})


DETECTOR = dict(
    flight=TINY["flight"],
    controller="indi+fdi",
    sensors="typical",
    envelope=dict(
        train=4, validation=2, test=2, corners=False, sensors=["typical"], onset_s=[0.9, 1.0]
    ),
    certify_members=4,
    free=["b_hat_inv"],
    optimizer=dict(TINY["optimizer"], iterations=2),
    # A detector that isolates healthy rotors (in half the training flights): a low threshold
    # held for a moment. The defaults isolate none there.
    start={"outer.fdi.threshold": 0.25, "outer.fdi.persistence": 0.03, "outer.fdi.holdoff": 0.06},
    detector={"generations": 2, "popsize": 6, "sigma0": 1.5},
)


def test_the_detector_stage_tunes_outer_fdi_and_every_output_flies_it(tmp_path, monkeypatch):
    """A +fdi tune searches the detector's gains after the attitude gains (tuning/detector.py):
    kept only if better on the selection draws, written to gains.json and the report, certified with
    them, and not searched again by a resume."""
    from tuning import detector

    cfg = config.build(DETECTOR)
    assert detector.applies(cfg.controller, cfg.free, cfg.detector)
    out = tmp_path / "run"
    summary = run.tune(cfg, out, progress=False)
    stage = summary["detector"]
    start, searched = stage["start"], stage["searched"]
    assert start["train"]["false_per_flight"] > 0  # the bad start does isolate healthy rotors
    assert searched["train"]["score"] < start["train"]["score"]
    assert stage["selection"] == 4
    assert (stage["kept"] == "searched") == detector.better(
        searched["selection"], start["selection"]
    )
    gains = json.loads((out / "gains.json").read_text())
    assert set(detector.FDI_FREE) <= set(gains["free"])
    for name, value in stage["gains"].items():  # the kept gains, flown and written
        assert gains["tuned"][f"outer.fdi.{name}"]["value"] == pytest.approx(value, rel=1e-5)
    assert "outer.fdi.threshold" in summary["tuning_ranges"]
    assert "Detector stage" in (out / "REPORT.md").read_text()
    # A resume after the stage reads its record from the checkpoint: no second search.
    monkeypatch.setattr(detector.Stage, "search", lambda *a, **k: pytest.fail("searched again"))
    problem = run.setup(cfg)
    saved, meta = checkpoint.load(out / run.CHECKPOINT_DIR)
    state = dict(selected_z=saved["selected_z"])
    wide, state, _ = detector.extend(problem, state, meta, out / run.CHECKPOINT_DIR, False)
    assert wide.space.size == problem.space.size + len(detector.FDI_FREE)


def test_a_ctrl_c_in_the_detector_stage_says_the_stage_runs_again(tmp_path, monkeypatch, capsys):
    from hexajax.cli.tune import interrupted
    from tuning import detector
    from tuning.driver import TuneInterrupted

    def ctrl_c(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(detector.Stage, "search", ctrl_c)
    problem = run.setup(config.build(DETECTOR))
    state = dict(selected_z=np.asarray(problem.space.flatten(problem.z0)))
    with pytest.raises(TuneInterrupted) as e:
        detector.extend(problem, state, {}, tmp_path / "ckpt", False)
    assert interrupted(e.value, tmp_path / "run") == 130
    err = capsys.readouterr().err
    assert "the attitude search is complete, the detector stage is not (--resume searches" in err


def test_the_detector_stage_searches_the_detector_gains_the_tune_did_not_free():
    from tuning import detector

    on = detector.DetectorSearch()
    assert not detector.applies(config.build(TINY).controller, ("tdc.b_hat_inv",), on)
    fdi = config.build(dict(TINY, controller="indi+fdi")).controller
    assert detector.applies(fdi, ("tdc.b_hat_inv",), on)
    assert detector.remaining(("tdc.b_hat_inv",)) == detector.FDI_FREE
    partial = ("tdc.b_hat_inv", "outer.fdi.threshold")
    assert detector.applies(fdi, partial, on)
    assert detector.remaining(partial) == detector.FDI_FREE[1:]
    assert not detector.applies(fdi, ("tdc.b_hat_inv", *detector.FDI_FREE), on)
    assert not detector.applies(fdi, ("tdc.b_hat_inv",), detector.DetectorSearch(generations=0))
    with pytest.raises(ConfigError, match=r"detector\.generations"):
        config.build(dict(TINY, detector={"generations": -1}))


def test_the_detector_score_counts_false_isolations_crashes_misses_and_delay():
    from types import SimpleNamespace

    from tuning.detector import record

    m = SimpleNamespace(
        fdi_false_alarms=np.array([1, 0, 0, 1]),
        crashed=np.array([False, False, True, False]),
        fdi_missed=np.array([0, 1, 0, 0]),
        fdi_delay_s=np.array([0.2, np.inf, 0.4, np.inf]),
    )
    # Dead (F1) and reversed (F4) rotors must be isolated, however the fault set is spelled.
    r = record(m, ["F1:1", "f1:2", "F4:3", "F2:4:0.5"], 6)
    assert r["false_per_flight"] == 0.5 and r["crash_share"] == 0.25
    assert r["missed_share"] == pytest.approx(1 / 3) and r["delay_s"] == pytest.approx(0.3)
    assert r["score"] == pytest.approx(50 + 25 + 20 / 3 + 0.3)


def test_the_detector_is_kept_by_fresh_draws_that_mirror_the_training_split():
    """Draws as many as training's, its corners where it flies them, noise keys of their own:
    the training split's shapes (no new compile), not its members."""
    from tuning import detector

    corners = dict(DETECTOR["envelope"], corners=True, train_corners=True)
    problem = run.setup(config.build(dict(DETECTOR, envelope=corners)))
    train, chosen = problem.ensembles["train"], detector.selection(problem).ensemble
    assert chosen.size == train.size > 4
    assert chosen.rows["faults"].tolist()[4:] == train.rows["faults"].tolist()[4:]  # corners
    assert not np.allclose(chosen.rows["onset_s"][:4], train.rows["onset_s"][:4])
    assert not np.array_equal(np.asarray(chosen.keys), np.asarray(train.keys))
    cartesian = run.setup(config.build(dict(TINY, controller="indi+fdi")))
    assert detector.selection(cartesian) is cartesian.objectives["validation"]


def test_the_noise_streams_of_splits_certification_adversary_and_selection_never_meet():
    """Each stream holds up to MAX_MEMBERS keys; the adversary's comes last (its min–max rounds
    follow it, tuning/minmax.ROUND_STRIDE apart, as many as a tune has)."""
    from tuning import adversary, certify, detector
    from tuning.ensemble import SPLIT_SEED_STRIDE, SPLITS

    ranges = [(i * SPLIT_SEED_STRIDE, config.MAX_MEMBERS) for i in range(len(SPLITS))]
    ranges += [(certify.CERTIFY_STREAM, config.MAX_MEMBERS)]
    ranges += [(detector.SELECTION_STREAM, config.MAX_MEMBERS)]
    ranges.sort()
    for (a, n), (b, _) in zip(ranges, ranges[1:]):
        assert a + n <= b, (a, n, b)
    assert ranges[-1][0] + ranges[-1][1] <= adversary.ADVERSARY_STREAM
