"""The fused-kernel backend (hexajax/kernel) against XLA: every translated primitive, whole
flights of each controller kind, gradients, and the fall back to XLA."""

from __future__ import annotations

import dataclasses
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

import hexajax as hj
from hexajax import kernel
from hexajax.errors import ConfigError
from hexajax.faults import Faults
from hexajax.kernel import build, codegen, fused
from hexajax.kernel.source import kernel_source

pytestmark = pytest.mark.skipif(build.compiler() is None, reason="no C++ compiler")

MEMBERS = 11  # not a multiple of the 8 lanes: the tail chunk is exercised


@pytest.fixture(autouse=True, scope="module")
def float32():
    """The kernel translates float32 steps (the simulator's default; the suite runs float64)."""
    jax.config.update("jax_enable_x64", False)
    yield
    jax.config.update("jax_enable_x64", True)


@pytest.fixture
def on_kernel():
    kernel.set_backend("kernel")
    yield
    kernel.set_backend("xla")


def _primitives(c, x):
    """One step using every rule of the generator; returns each result by name."""
    a, v, n, flag = c
    m = jnp.array([[1.0, 2.0, -0.5], [0.25, -1.0, 2.0]], jnp.float32)
    w = jnp.stack([a, x, a * x])
    i = n % 3
    grid = jnp.stack([v, v * 2.0, -v])  # (3, 3)
    system = jnp.stack(  # rows chosen so that partial pivoting swaps rows
        [
            jnp.stack([0.5 * x, 3.0 + a, 0.2, -0.1]),
            jnp.stack([4.0 + jnp.abs(a), x, 0.5, 0.1]),
            jnp.stack([0.3, -0.2, 5.0 + x * x, a]),
            jnp.stack([x, 0.1, -0.3, 3.5]),
        ]
    )
    rhs = jnp.stack([a, x, jnp.float32(1.0), a * x])
    out = dict(
        add=a + x,
        sub=a - x,
        mul=a * x,
        div=a / (x + 3.0),
        neg=-a,
        abs=jnp.abs(x),
        sign=jnp.sign(x),
        max=jnp.maximum(a, x),
        min=jnp.minimum(a, x),
        square=jnp.square(x),
        integer_pow=x**3 + x**-2,
        sqrt=jnp.sqrt(jnp.abs(x)),
        rsqrt=jax.lax.rsqrt(jnp.abs(x) + 1.0),
        exp=jnp.exp(x),
        log=jnp.log(jnp.abs(x) + 0.1),
        sin=jnp.sin(x),
        cos=jnp.cos(x),
        tanh=jnp.tanh(x),
        atan2=jnp.arctan2(x, a),
        asin=jnp.arcsin(jnp.clip(x, -1, 1)),
        logistic=jax.nn.sigmoid(x),
        rem=jnp.fmod(x * 7.0, 2.0),
        round=jnp.round(x * 3.0),
        floor=jnp.floor(x * 3.0),
        clamp=jax.lax.clamp(np.float32(-0.5), x, np.float32(0.5)),
        select=jnp.where(x > a, x, a),
        select_int=jax.lax.select_n(i, a, x, a * x),
        compare=(x >= a) & (x != 0.0) | ~(x < 0.1),
        is_finite=jnp.isfinite(a / x),
        convert=(x * 10.0).astype(jnp.int32).astype(jnp.float32) + flag.astype(jnp.float32),
        dot=m @ w,
        sum=jnp.sum(grid, axis=1),
        cumsum=jnp.cumsum(grid, axis=1).ravel(),
        cummax=jax.lax.cummax(grid, axis=0, reverse=True).ravel(),
        reduce_max=jnp.max(grid, axis=0),
        reduce_min=jnp.min(grid),
        reduce_and=jnp.all(grid > -1.0),
        transpose=grid.T.ravel(),
        slice=grid[1:, ::2].ravel(),
        concatenate=jnp.concatenate([v, w, v[:1]]),
        broadcast=jnp.broadcast_to(v[:, None], (3, 2)).ravel() * x,
        dynamic_slice=jax.lax.dynamic_slice(grid, (i, 0), (1, 3)).ravel(),
        dynamic_update=jax.lax.dynamic_update_slice(grid, v[None, :] * x, (i, 0)).ravel(),
        cond=jax.lax.cond(x > 0, lambda: a + 1.0, lambda: a * x),
        inner_scan=jax.lax.scan(lambda s, y: (s * 0.5 + y, s), a, v)[0],
        solve=jnp.linalg.solve(system, rhs),  # custom_linear_solve, lu, triangular_solve, gather
        triangular=jax.scipy.linalg.solve_triangular(system, rhs, lower=False, trans=1),
        sort=jnp.sort(jnp.stack([x, a, -x, a * x, x])),
        argsort=jnp.argsort(jnp.stack([x, a, -x, a * x])),
        gather=rhs[jnp.argsort(jnp.stack([x, a, -x, a * x]))],
    )
    new = (
        jnp.where(jnp.isfinite(out["div"]), out["div"], 0.0) * 0.9 + 0.1,
        v * 0.5 + x,
        n + 1,
        ~flag,
    )
    return new, out


def _carry(a0):
    return (a0, jnp.stack([a0, -a0, 2.0 * a0]), jnp.int32(0), a0 > 0)


def _fly(a0, xs):
    return kernel.scan(_primitives, _carry(a0), xs)


def _rule_names():
    jax.config.update("jax_enable_x64", False)
    try:
        return sorted(jax.eval_shape(_primitives, _carry(jnp.float32(0)), jnp.float32(0))[1])
    finally:
        jax.config.update("jax_enable_x64", True)


RULES = _rule_names()


@pytest.fixture(scope="module")
def primitive_runs():
    rng = np.random.default_rng(0)
    a0 = jnp.asarray(rng.normal(size=MEMBERS), jnp.float32)
    xs = jnp.asarray(rng.normal(size=(MEMBERS, 7)), jnp.float32)
    xs = xs.at[0, 2].set(0.0).at[1, 0].set(0.0)  # divisions by zero: is_finite false
    fly = jax.jit(jax.vmap(_fly))
    kernel.set_backend("xla")
    reference = fly(a0, xs)
    kernel.set_backend("kernel")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a fall back to XLA would pass vacuously
            fused = jax.jit(jax.vmap(_fly))(a0, xs)
    finally:
        kernel.set_backend("xla")
    return reference, fused


# libm and XLA approximate the transcendental functions differently, and fuse different
# products into multiply-adds: a few float32 ulp.
ROUNDOFF = dict(rtol=3e-6, atol=1e-7)


@pytest.mark.parametrize("name", RULES)
def test_every_primitive_matches_xla(primitive_runs, name):
    """Step by step over 7 steps: the carry's round-off differences feed the later steps."""
    reference, fused = primitive_runs
    want, got = np.asarray(reference[1][name]), np.asarray(fused[1][name])
    assert want.shape == got.shape and want.dtype == got.dtype
    if want.dtype == np.float32:
        np.testing.assert_allclose(got, want, **ROUNDOFF)
    else:
        np.testing.assert_array_equal(got, want)


def test_the_carry_matches_xla(primitive_runs):
    reference, fused = primitive_runs
    for want, got in zip(jax.tree.leaves(reference[0]), jax.tree.leaves(fused[0])):
        np.testing.assert_allclose(np.asarray(got), np.asarray(want), **ROUNDOFF)


@pytest.fixture(scope="module")
def flights():
    """Short paper flights (rotor 3 fails at 1 s), 11 members: XLA, the kernel, and XLA again
    with the mass one float32 ulp heavier (the flight's own sensitivity to round-off)."""
    vehicle = hj.VehicleParams.default()
    heavier = dataclasses.replace(
        vehicle, mass=float(np.nextafter(np.float32(vehicle.mass), np.float32(np.inf)))
    )
    runs = {}
    for spec, sensors in FLIGHTS:
        scenario = hj.Scenario.paper(
            vehicle, duration=2.0, sensors=sensors and hj.Sensors.preset(sensors)
        )
        scenario = dataclasses.replace(scenario, faults=Faults.make([dict(motor=3, onset=1.0)]))
        batch = hj.stack([scenario] * MEMBERS)
        keys = np.asarray(jax.random.split(jax.random.PRNGKey(3), MEMBERS))
        controller = hj.control.make(spec, vehicle=vehicle)
        kernel.set_backend("xla")
        label = f"{spec} {sensors or 'ideal'}"
        runs[label] = [
            hj.simulate_ensemble(v, controller, batch, keys, record=True)
            for v in (vehicle, heavier)
        ]
        kernel.set_backend("kernel")
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a fall back to XLA would pass vacuously
            runs[label].append(hj.simulate_ensemble(vehicle, controller, batch, keys, record=True))
        kernel.set_backend("xla")
    return runs


# Every controller kind (indi: tdc's step but for the control law), the detector with both
# allocators (px4+fdi solves with an LU factorisation), and the sensor model.
FLIGHTS = (("tdc", None), ("pid", None), ("px4", None), ("tdc+fdi", None), ("px4+fdi", "harsh"))


def _until_chaotic(reference, nudged):
    """Steps until the mass's ulp alone has moved the attitude by 0.5° (then the flight is
    chaotic: any two roundings part ways)."""
    moved = np.max(np.abs(np.asarray(nudged.euler) - np.asarray(reference.euler)), axis=(0, 2))
    return int(np.argmax(np.maximum.accumulate(moved) > np.radians(0.5)) or moved.size)


@pytest.mark.parametrize("label", ["tdc ideal", "pid ideal", "px4 ideal"])
def test_whole_flights_match_xla_to_round_off(flights, label):
    """The kernel's flight differs from XLA's by no more than XLA's own differs when the mass
    moves by one ulp (×4, plus 16 ulp of the signal), through the fault. The sensitivity at a
    step is the most any member's has grown by then: where a flight diverges after the fault,
    how much of a rounding difference its unstable mode picks up depends on which rounding
    (px4's last steps on an AVX-512 CPU: the kernel 1.6e-5 rad from XLA on a member whose
    mass nudge moved it less, where another member's moved 6.7e-4 rad)."""
    reference, nudged, fused = flights[label]
    until = _until_chaotic(reference, nudged)
    assert until >= 150
    for field in ("euler", "body_rates", "rotor_speed"):
        want, got, near = (
            np.asarray(getattr(r, field))[:, :until] for r in (reference, fused, nudged)
        )
        moved = np.max(np.abs(near - want), axis=0, keepdims=True)  # the most-moved member
        sensitivity = np.maximum.accumulate(moved, axis=1)
        allowed = 16 * np.finfo(np.float32).eps * np.max(np.abs(want))
        worst = np.max(np.abs(got - want) - 4.0 * sensitivity)
        assert worst <= allowed, (field, worst, allowed, until)
    assert np.sum(reference.crashed[:, -1]) == np.sum(fused.crashed[:, -1])


@pytest.mark.parametrize("label", ["tdc+fdi ideal", "px4+fdi harsh"])
def test_detector_flights_isolate_the_same_rotor_at_the_same_time(flights, label):
    """Looser than the above, for measured reasons: on the ground at t = 0 the fault-aware
    allocator's problem is degenerate (rotor pairs tie), and round-off picks another point of
    its null space (rotor commands 4 rad/s apart at step 0, the same forces: the attitudes
    agree to 1e-6 rad after 5 steps), which later moves the post-fault attitude by up to
    0.006 rad; the sensor model differentiates the velocity into a specific force (one step
    of each differs there by 1,000 ulp, measured with typical sensing). The detector's verdict
    must not move."""
    reference, nudged, fused = flights[label]
    for field in ("fdi_rotors", "fdi_time_s", "crashed"):
        np.testing.assert_array_equal(
            np.asarray(getattr(fused.metrics, field)), np.asarray(getattr(reference.metrics, field))
        )
    until = _until_chaotic(reference, nudged)
    assert until >= 25
    gap = np.abs(np.asarray(fused.euler) - np.asarray(reference.euler))[:, :until]
    assert np.max(gap) < 0.02  # measured: 0.006 (tdc+fdi), 0.011 rad (px4+fdi, harsh)


def test_gradients_are_xlas(on_kernel):
    """A differentiated flight runs on XLA (custom_jvp): the kernel's gradient is jax.grad's."""
    xs = jnp.linspace(-1.0, 1.0, 5 * MEMBERS, dtype=jnp.float32).reshape(MEMBERS, 5)

    def loss(a0):
        return jnp.sum(jax.vmap(_fly)(a0, xs)[0][0])

    a0 = jnp.linspace(0.1, 0.9, MEMBERS, dtype=jnp.float32)
    fused_grad = jax.grad(loss)(a0)
    forward = jax.jvp(loss, (a0,), (jnp.ones_like(a0),))[1]
    kernel.set_backend("xla")
    np.testing.assert_array_equal(fused_grad, jax.grad(loss)(a0))
    np.testing.assert_allclose(forward, jnp.sum(jax.grad(loss)(a0)), rtol=1e-5)


def test_an_unsupported_primitive_flies_on_xla_with_one_notice(on_kernel, monkeypatch):
    monkeypatch.setattr(fused, "_noticed", set())

    def step(c, x):
        return jax.lax.while_loop(lambda v: v < x, lambda v: v + 1.0, c), c

    fly = jax.jit(lambda xs: kernel.scan(step, jnp.float32(0.0), xs))
    xs = jnp.arange(4.0, dtype=jnp.float32)
    with pytest.warns(UserWarning, match="fused kernel: primitive while; flying on XLA"):
        got = fly(xs)
    kernel.set_backend("xla")
    np.testing.assert_array_equal(got[0], jax.lax.scan(step, jnp.float32(0.0), xs)[0])


def test_without_a_compiler_it_flies_on_xla(on_kernel, monkeypatch):
    monkeypatch.setattr(build, "compiler", lambda: None)
    for cache in ("_built", "_noticed"):  # built by the tests above, and said once
        monkeypatch.setattr(fused, cache, type(getattr(fused, cache))())
    with pytest.warns(UserWarning, match="no C.. compiler"):
        got = jax.jit(lambda a0, xs: _fly(a0, xs)[0][0])(jnp.float32(0.5), jnp.ones(3, jnp.float32))
    assert np.isfinite(got)


def test_a_float64_step_is_named_unsupported():
    jax.config.update("jax_enable_x64", True)
    try:
        closed = jax.make_jaxpr(lambda c, x: (c * x, c))(np.float64(1), np.float64(2))
    finally:
        jax.config.update("jax_enable_x64", False)
    with pytest.raises(codegen.Unsupported, match="float64"):
        kernel_source(closed, 1)


def test_a_bad_backend_is_one_clear_error(monkeypatch):
    with pytest.raises(ConfigError, match="backend: 'gpu' is not one of xla, kernel"):
        kernel.set_backend("gpu")
    monkeypatch.setattr(fused, "_backend", None)  # no set_backend: the environment decides
    monkeypatch.setenv("HEXAJAX_BACKEND", "fast")
    with pytest.raises(ConfigError, match="HEXAJAX_BACKEND: 'fast' is not one of xla, kernel"):
        kernel.backend()


SWEEP = """duration = 2.0
fault_spacing = 0.5
chunk_size = 8
controllers = ["pid", "tdc"]
[axes]
faults = ["none", "F1:1", "F1:2+F1:4"]
onsets = [0.5]
turbulence = ["calm", "moderate"]
gust = [0.0]
shear = [0.0]
seeds = 2
mass_scale = [1.0]
inertia_scale = [1.0]
"""
ENVELOPE = """[envelope]
faults = ["F1:3"]
sensors = ["ideal"]
onset_s = [1.0, 1.2]
inertia_scale = [0.9, 1.1]
"""
# What a command writes that depends on how the flights ran; the verdicts must not move.
COMMANDS = {
    "sweep": (
        lambda d: ["--config", str(d / "sweep.toml")],
        "results.parquet",
        ("success", "crashed", "crash_reason", "controller_failure"),
    ),
    "certify": (
        lambda d: (
            ["--envelope", str(d / "env.toml"), "--members", "6", "--duration", "3"]
            + ["--adversarial-starts", "0"]
        ),
        "members.csv",
        ("crashed", "passed"),
    ),
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_commands_give_xlas_results_on_the_kernel(command, tmp_path, capsys, monkeypatch):
    """A command's tables from both backends: the same exit status and verdicts, and every
    number within float32 round-off grown over a 2–3 s flight: 1e-4 of the value plus 1e-5 of
    its column's median size (measured: at most half of that, the sweep's horizontal
    excursion; the certificate's costs 0.006 of it)."""
    from hexajax.cli import main

    monkeypatch.setattr(fused, "_backend", fused._backend)  # main() sets it: put back after
    monkeypatch.setattr(fused, "_noticed", set())  # a fall back is said again, not swallowed
    calls = []
    monkeypatch.setattr(fused, "_fused", lambda *a, _f=fused._fused: calls.append(1) or _f(*a))
    (tmp_path / "sweep.toml").write_text(SWEEP)
    (tmp_path / "env.toml").write_text(ENVELOPE)
    options, table, verdicts = COMMANDS[command]
    frames, codes = {}, {}
    for backend in ("xla", "kernel"):
        out = tmp_path / backend
        argv = [command, *options(tmp_path), "--out", str(out), "--no-progress"]
        codes[backend] = main([*argv, "--no-cache", "--backend", backend])
        assert "flying on XLA" not in capsys.readouterr().err  # no fall back
        read = pd.read_parquet if table.endswith(".parquet") else pd.read_csv
        frames[backend] = read(out / table)
        assert bool(calls) == (backend == "kernel")  # the kernel flew, and only there
    assert codes["kernel"] == codes["xla"] in (0, 1)
    reference, result = frames["xla"], frames["kernel"]
    assert len(reference) == len(result) > 0
    for column in verdicts:
        assert list(result[column]) == list(reference[column]), column
    numbers = [c for c in reference.select_dtypes("number") if c not in verdicts]
    assert numbers
    want, got = (f[numbers].to_numpy(float) for f in (reference, result))
    finite = np.isfinite(want)
    np.testing.assert_array_equal(got[~finite], want[~finite])  # no detection: NaN or inf
    size = pd.DataFrame(np.abs(want)).where(finite).median().fillna(0.0).to_numpy()
    allowed = 1e-4 * np.abs(np.where(finite, want, 0.0)) + 1e-5 * size
    gap = np.abs(np.where(finite, got, 0.0) - np.where(finite, want, 0.0))
    excess = gap / np.maximum(allowed, 1e-30)
    assert np.all(excess <= 1.0), dict(zip(numbers, np.max(excess, axis=0)))
