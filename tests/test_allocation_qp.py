"""The constrained (wls) allocator: exact against an exhaustive search of every working set,
exact when the request is feasible, inside the rotor limits always, yaw given up first,
differentiable away from switching points, and accurate when warm-started in a loop."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import hexajax as hj
from hexajax.allocation import (
    WLS_ITERATIONS,
    WLS_STEP_ITERATIONS,
    Allocator,
    allocate_components,
    allocate_wls,
    wls_start,
)

V = hj.VehicleParams.default()
ALLOC = Allocator.for_vehicle(V)
G = np.asarray(ALLOC.gamma)  # wrench per unit x = Ω²/Ω_max²
H, K = np.asarray(ALLOC.qp_h), np.asarray(ALLOC.qp_k)
N = V.n_rotors
FULL = np.concatenate([G[:1].sum(1), 0.5 * np.abs(G[1:]).sum(1)])  # full range of each row


def _exhaustive(c, off):
    """The box-QP minimiser by trying every working set (each rotor at 0, at 1 or free)."""
    best = None
    for pattern in itertools.product((0, 1, 2), repeat=N):
        if any(o and p != 0 for o, p in zip(off, pattern)):
            continue
        x = np.array([1.0 if p == 1 else 0.0 for p in pattern])
        free = [i for i, p in enumerate(pattern) if p == 2]
        fixed = [i for i, p in enumerate(pattern) if p != 2]
        if free:
            x[free] = np.linalg.solve(
                H[np.ix_(free, free)], c[free] - H[np.ix_(free, fixed)] @ x[fixed]
            )
        if np.all(x >= -1e-12) and np.all(x <= 1 + 1e-12):
            value = 0.5 * x @ H @ x - c @ x
            if best is None or value < best[0] - 1e-15:
                best = (value, x)
    return best[1]


@jax.jit
def _solve(wrench, off):
    cmd, saturated, _ = allocate_wls(ALLOC, *wrench, off=tuple(off))
    return jnp.stack(cmd) ** 2 / ALLOC.sq_max, saturated


def _requests(rng, n):
    """Random wrenches from hover to beyond the vehicle's limits, and random rotor losses."""
    for _ in range(n):
        off = np.zeros(N, bool)
        off[rng.choice(N, rng.integers(0, 3), replace=False)] = True
        wrench = np.concatenate([[rng.uniform(0.0, 1.2)], rng.normal(0.0, 0.4, 3)]) * FULL
        yield wrench, off


def test_matches_an_exhaustive_search_on_random_requests():
    rng = np.random.default_rng(0)
    worst = 0.0
    for wrench, off in _requests(rng, 40):
        x, _ = _solve(jnp.asarray(wrench), jnp.asarray(off))
        worst = max(worst, np.max(np.abs(np.asarray(x) - _exhaustive(K @ wrench, off))))
    assert worst < 1e-7, worst


def test_returns_a_feasible_request_exactly():
    rng = np.random.default_rng(1)
    for _ in range(40):
        off = np.zeros(N, bool)
        off[rng.choice(N, rng.integers(0, 3), replace=False)] = True
        x_true = np.where(off, 0.0, rng.uniform(0.05, 0.95, N))
        wrench = G @ x_true
        x, _ = _solve(jnp.asarray(wrench), jnp.asarray(off))
        # Exact up to the null-space regulariser's bias (hexajax.allocation: ≤ 6e-5 measured).
        assert np.max(np.abs(G @ np.asarray(x) - wrench) / FULL) < 1e-4


def test_rotor_limits_hold_for_any_request():
    rng = np.random.default_rng(2)
    for _ in range(40):
        off = rng.random(N) < 0.3
        wrench = rng.normal(0.0, 3.0, 4) * FULL  # far outside what the rotors can give
        x, _ = _solve(jnp.asarray(wrench), jnp.asarray(off))
        x = np.asarray(x)
        assert np.all(x >= 0.0) and np.all(x <= 1.0 + 1e-12)
        assert np.all(x[off] == 0.0)


def test_yaw_is_given_up_before_thrust_and_roll_pitch():
    # One rotor out (PNPNPN): hover sits on the edge of what the rotors can do with yaw held
    # (docs/acai.md: ACAI 0): the yaw moment the lost (+ spin) rotor gave is out of reach,
    # the other sign is not; thrust and roll/pitch are kept either way.
    off = np.array([False, False, True, False, False, False])
    for yaw, reachable in ((0.2, False), (-0.2, True)):
        wrench = np.array([V.mass * V.gravity, 0.0, 0.0, yaw * FULL[3]])
        x, _ = _solve(jnp.asarray(wrench), jnp.asarray(off))
        got = G @ np.asarray(x)
        np.testing.assert_allclose(got[:3] / FULL[:3], wrench[:3] / FULL[:3], atol=2e-3)
        if reachable:
            assert abs(got[3] - wrench[3]) < 1e-4 * FULL[3]
        else:
            assert abs(got[3]) < 0.5 * abs(wrench[3])  # the yaw it gave up


def test_redistributes_what_clipping_throws_away():
    # Feasible requests whose pseudo-inverse solution leaves the rotor limits: the clipping
    # allocator loses part of them, the wls allocator none.
    rng = np.random.default_rng(5)
    pinv = np.asarray(ALLOC.gamma_pinv) / ALLOC.sq_max  # wrench → x = Ω²/Ω_max²
    worst_wls, clip_errors = 0.0, []
    for _ in range(400):
        x_true = rng.choice([0.0, 1.0], N) * 0.6 + rng.uniform(0.0, 0.4, N)
        wrench = G @ x_true
        if np.all((pinv @ wrench >= 0) & (pinv @ wrench <= 1)):
            continue  # the pseudo-inverse is inside the limits: nothing to redistribute
        x, _ = _solve(jnp.asarray(wrench), jnp.zeros(N, bool))
        clip = np.stack(allocate_components(ALLOC, *map(jnp.asarray, wrench))[0]) ** 2
        worst_wls = max(worst_wls, np.max(np.abs(G @ np.asarray(x) - wrench) / FULL))
        clip_errors.append(np.max(np.abs(G @ (clip / ALLOC.sq_max) - wrench) / FULL))
    assert len(clip_errors) > 50
    assert worst_wls < 1e-4
    assert np.median(clip_errors) > 1e-2, np.median(clip_errors)


def test_gradients_are_finite_and_match_finite_differences_away_from_switches():
    """Through the allocator as a rollout runs it: warm-started from the solution's working set
    (what the previous control period leaves), WLS_STEP_ITERATIONS iterations."""
    rng = np.random.default_rng(3)
    cold = jax.jit(lambda w: allocate_wls(ALLOC, *w)[2])

    def run(w, state):
        cmd, _, (_, at_lo, at_hi) = allocate_wls(
            ALLOC, *w, start=state, iterations=WLS_STEP_ITERATIONS
        )
        return jnp.stack(cmd), jnp.stack(at_lo + at_hi)

    speeds = jax.jit(lambda w, state: run(w, state)[0])
    working_set = jax.jit(lambda w, state: run(w, state)[1])
    jac = jax.jit(jax.jacrev(speeds))
    checked = 0
    for wrench, _ in _requests(rng, 40):
        w = jnp.asarray(wrench)
        state = cold(w)
        x = np.asarray(speeds(w, state)) ** 2 / ALLOC.sq_max
        free = ~np.asarray(working_set(w, state)).reshape(2, N).any(axis=0)
        if np.any(free & ((x < 0.02) | (x > 0.98))):
            continue  # a free rotor near a bound: a small change may switch the working set
        j = np.asarray(jac(w, state))
        assert np.all(np.isfinite(j))
        for r in range(4):
            e = np.zeros(4)
            # Not smaller: the null-space regulariser makes the solve amplify round-off (the
            # output noise is ~1e-10 relative in float64, tests/test_allocation_qp.py).
            e[r] = h = 1e-3 * FULL[r]
            same = [
                np.array_equal(working_set(w + s * e, state), working_set(w, state))
                for s in (1, -1)
            ]
            if not all(same):
                continue  # a multiplier at zero: a switching point
            fd = (np.asarray(speeds(w + e, state)) - np.asarray(speeds(w - e, state))) / (2 * h)
            np.testing.assert_allclose(j[:, r], fd, rtol=1e-3, atol=1e-5 * np.abs(fd).max())
        checked += 1
        if checked == 4:
            break
    assert checked == 4, checked


def test_warm_started_iterations_track_the_exact_solution_in_a_loop():
    """Each control period runs WLS_STEP_ITERATIONS from the previous period's solution."""
    rng = np.random.default_rng(4)
    steps = 600
    t = np.arange(steps)
    walk = np.cumsum(rng.normal(0.0, 0.02, (steps, 3)), axis=0)
    wrench = np.column_stack(
        [
            V.mass * V.gravity * (1.3 + 0.5 * np.sin(t / 100)),
            *(0.3 * np.sin(walk[:, i] + t / (50 + 30 * i)) * FULL[i + 1] for i in range(3)),
        ]
    )
    for off in [(False,) * N, (True, False, True, False, False, False)]:

        def step(state, w, off=off):
            cmd, _, state = allocate_wls(
                ALLOC, *w, off=off, start=state, iterations=WLS_STEP_ITERATIONS
            )
            exact = allocate_wls(ALLOC, *w, off=off, iterations=WLS_ITERATIONS)[0]
            return state, (jnp.stack(cmd), jnp.stack(exact))

        start = wls_start(ALLOC, (jnp.asarray(V.hover_rotor_speed()),) * N)
        _, (cmd, exact) = jax.jit(lambda w, s=step, s0=start: jax.lax.scan(s, s0, w))(wrench)
        error = np.abs(G @ (np.asarray(cmd).T ** 2 - np.asarray(exact).T ** 2)) / ALLOC.sq_max
        error = (error / FULL[:, None]).max(axis=0)
        assert np.mean(error < 1e-6) > 0.99, np.mean(error < 1e-6)
        assert error[3:].max() < 0.05, error[3:].max()  # from hover at t = 0: a few periods


@pytest.mark.parametrize("spec", ["tdc+wls", "pid+wls"])
def test_wls_flies_the_healthy_hover(spec):
    controller = hj.control.make(spec, vehicle=V)
    m = hj.simulate_metrics(V, controller, hj.Scenario.hover(V, duration=2.0))
    assert not bool(m.crashed) and float(m.altitude_max_dev_m[0]) < 0.01
