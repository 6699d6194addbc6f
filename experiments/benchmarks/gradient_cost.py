"""What a gradient costs against an evaluation, on the tuning problem itself.

The quick preset's training ensemble (20 members × 600 steps) with 6 free gains (the default
ω_n, ζ, B̂⁻¹ on roll and pitch) and with 12 (adding τ and four heave/yaw-loop gains). For each:
an evaluation of the training cost, the reverse-mode gradient with and without block
rematerialisation, forward mode, and a reverse-mode gradient over a mini-batch of half the
members. Every variant is compiled first, then timed in alternating rounds (median), in one
process. Prints one JSON line per configuration.

    python experiments/benchmarks/gradient_cost.py [--rounds 5] [--x64]
"""

from __future__ import annotations

import argparse
import dataclasses
import json

from timing import first_and_median  # this folder is on sys.path when run as a script

FREE = {
    6: ["omega_n", "zeta", "b_hat_inv"],
    12: [
        "omega_n",
        "zeta",
        "b_hat_inv",
        "tau",
        "outer.altitude_kp",
        "outer.climb_kp",
        "outer.climb_ki",
        "outer.yaw_rate_kp",
    ],
}


def _half(objective):
    """The objective over the first half of the members (a mini-batch of the same shape each
    step: one compile)."""
    import jax

    ens = objective.ensemble
    n = ens.size // 2
    half = dataclasses.replace(
        ens,
        scenario=jax.tree.map(lambda x: x[:n], ens.scenario),
        keys=ens.keys[:n],
        rows=ens.rows.iloc[:n],
    )
    return dataclasses.replace(objective, ensemble=half)


def measure(n_free: int, rounds: int) -> dict:

    from tuning import config, run

    cfg = config.build({"free": FREE[n_free]}, preset="quick")
    problem = run.setup(cfg)
    obj, z = problem.objectives["train"], problem.z0
    no_remat = dataclasses.replace(obj, remat=False)
    half = _half(no_remat)
    calls = {
        "evaluate": lambda: obj.evaluate(z)[0],
        "reverse_remat": lambda: obj.value_and_grad(z, "reverse"),
        "reverse_no_remat": lambda: no_remat.value_and_grad(z, "reverse"),
        "forward": lambda: obj.value_and_grad(z, "forward"),
        "reverse_half_batch": lambda: half.value_and_grad(z, "reverse"),
    }
    compile_s, median = first_and_median(calls, rounds)
    out = dict(
        free_scalars=problem.space.size,
        members=problem.ensembles["train"].size,
        steps=round(cfg.flight.duration / cfg.flight.dt),
        rounds=rounds,
        seconds={k: round(v, 4) for k, v in median.items()},
        over_evaluate={k: round(v / median["evaluate"], 2) for k, v in median.items()},
        first_call_s=compile_s,
    )
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--x64", action="store_true", help="float64 (default float32, as the CLI)")
    args = p.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", args.x64)
    for n in FREE:
        print(json.dumps(measure(n, args.rounds)), flush=True)


if __name__ == "__main__":
    main()
