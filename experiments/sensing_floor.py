"""The post-fault RMS attitude error that sensing alone forces on a perfect controller: the
bound behind the certification's 5° criterion (docs/robust_tuning.md, "Is 5° within reach?").

A perfect controller of closed-loop bandwidth ω_b tracks the attitude it *reads*: the true
attitude then follows T(s) (θ_cmd − n), with n the estimate error (read − true) and T a
first-order loop at ω_b, so sensing alone leaves an error T·n however good the controller is.
This flies the sensor model (IMU noise, vibration, turn-on biases, the complementary estimator,
latency) in hover with no fault and no wind for N noise realisations per preset, filters each
member's n through T and takes its RMS over the certification's post-fault window (from the
latest onset of the default envelope, 2.5 s, to the end of its 6 s flight). Prints, per preset,
the median and 95th percentile of the worse axis and the share of members whose floor alone is
≥ the pass bar: no controller of that bandwidth can pass them. Two errors: the one the metrics
judge (against the attitude offset by the ground alignment's tilt, constant through a flight
and invisible to every gain) and the true attitude's (that tilt included).

    python experiments/sensing_floor.py [--members 512] [--bandwidth 6.0] [--bar 5.0]
"""

from __future__ import annotations

import argparse

import jax
import numpy as np

import hexajax as hj
from hexajax.pytree import stack
from hexajax.step import ClosedLoop

WINDOW_S = (2.5, 6.0)  # the default envelope's latest onset to the end of its flight


def first_order(x, t, bandwidth):
    """x (N, T, ...) through ω_b / (s + ω_b), exact for a zero-order hold at t's spacing."""
    a = np.exp(-bandwidth * (t[1] - t[0]))
    y = np.empty_like(x)
    y[:, 0] = x[:, 0]
    for k in range(1, x.shape[1]):
        y[:, k] = a * y[:, k - 1] + (1 - a) * x[:, k - 1]
    return y


def floors(preset: str, members: int, bandwidth: float, seed: int = 1) -> dict[str, np.ndarray]:
    """{"judged", "true"}: (members,) worse-axis RMS [deg] over WINDOW_S of T·n − n₀, the error
    the metrics judge (against the attitude offset by the ground alignment's tilt n₀,
    hexajax/metrics.py; the key's first half draws it, as the rollout does), and of T·n, the
    true attitude's (the alignment tilt included)."""
    vehicle = hj.VehicleParams.default()
    scenario = hj.Scenario.hover(vehicle, duration=WINDOW_S[1], sensors=hj.Sensors.preset(preset))
    base = jax.random.PRNGKey(seed)
    keys = np.stack([np.asarray(jax.random.fold_in(base, i)) for i in range(members)])
    traj = hj.simulate_ensemble(
        vehicle, hj.TDC.paper(vehicle), stack([scenario] * members), keys, record=True
    )
    t = np.asarray(traj.t)
    t = t[0] if t.ndim == 2 else t
    n = np.degrees(np.asarray(traj.euler_read)[..., :2] - np.asarray(traj.euler)[..., :2])
    error = first_order(n, t, bandwidth)
    window = t >= WINDOW_S[0]
    loop = ClosedLoop(vehicle, hj.TDC.paper(vehicle), scenario)
    inits = jax.vmap(lambda k: loop.init(jax.random.split(k)[0]).sensing.alignment)(keys)
    n0 = np.degrees(np.stack([np.asarray(a) for a in inits], axis=-1))[:, None, :]

    def rms(e):
        return np.sqrt(np.mean(e[:, window] ** 2, axis=1)).max(axis=1)

    return {"judged": rms(error - n0), "true": rms(error)}


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--members", type=int, default=512)
    p.add_argument("--bandwidth", type=float, default=6.0, help="ω_b [rad/s]")
    p.add_argument("--bar", type=float, default=5.0, help="the pass bar [deg RMS]")
    args = p.parse_args()
    print(f"perfect controller, ω_b = {args.bandwidth:g} rad/s, {args.members} members/preset")
    print("| sensors | error | median [deg] | p95 [deg] | max [deg] | share ≥ bar | pass ceiling |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for preset in ("typical", "harsh"):
        for kind, f in floors(preset, args.members, args.bandwidth).items():
            share = float(np.mean(f >= args.bar))
            print(
                f"| {preset} | {kind} | {np.median(f):.2f} | {np.percentile(f, 95):.2f} | "
                f"{f.max():.2f} | {share:.1%} | {1 - share:.1%} |"
            )


if __name__ == "__main__":
    main()
