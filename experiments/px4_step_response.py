"""PX4's Typhoon H480 defaults flying ±10° roll steps in hexajax, against what PX4's gains and
filters predict (``hexajax.px4.linear``: the roll axis linearised at hover, written apart from
the rollout). Prints rise time, overshoot and the RMS gap; docs/px4.md quotes the output.

    python experiments/px4_step_response.py [--dt 0.0025]
"""

from __future__ import annotations

import argparse
import dataclasses
import math

import numpy as np

from hexajax import Scenario, simulate
from hexajax.px4.linear import roll_moment_gain, roll_step
from hexajax.px4.typhoon import px4_controller, typhoon_h480
from hexajax.scenario import CommandSchedule

STEP_DEG = 10.0


def rise_and_overshoot(t, phi, start, end):
    w = (t >= start) & (t < end)
    tt, x = t[w] - start, phi[w] / math.radians(STEP_DEG)
    return tt[np.argmax(x >= 0.9)] - tt[np.argmax(x >= 0.1)], 100.0 * (x.max() - 1.0)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dt", type=float, default=0.0025, help="control period [s] (PX4: 400 Hz)")
    args = p.parse_args()
    v, c = typhoon_h480().without_drag(), px4_controller()
    s = math.radians(STEP_DEG)
    sc = Scenario.hover(v, duration=4.0, dt=args.dt)
    sc = dataclasses.replace(
        sc,
        commands=CommandSchedule(
            np.array([0.0, 1.0, 2.5]),
            np.array([[10.0, 0, 0, 0], [10.0, s, 0, 0], [10.0, -s, 0, 0]]),
        ),
    )
    tr = simulate(v, c, sc)
    t, flown = np.asarray(tr.t), np.asarray(tr.euler)[:, 0]
    predicted = roll_step(c, v, t, np.where(t >= 2.5, -s, np.where(t >= 1.0, s, 0.0)), args.dt)
    print(
        f"Typhoon H480, PX4 airframe 6011 gains, dt = {args.dt} s; roll moment per unit "
        f"normalised torque at hover G = {roll_moment_gain(c, v):.3f} N m"
    )
    for name, phi in (("6-DOF flight", flown), ("linear prediction", predicted)):
        rise, over = rise_and_overshoot(t, phi, 1.0, 2.5)
        print(f"{name:18s} +10° step: rise (10-90 %) {1e3 * rise:.1f} ms, overshoot {over:.2f} %")
    gap = math.degrees(np.sqrt(np.mean((flown - predicted) ** 2)))
    print(
        f"RMS gap over the flight (+10° then -10°): {gap:.3f}°; crashed: {bool(tr.metrics.crashed)}"
    )


if __name__ == "__main__":
    main()
