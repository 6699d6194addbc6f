"""Cost of one optimiser step against the training ensemble's size, and per-member gain copies.

The default noise-aware tune's problem (``hexajax tune --sensors typical``: the default envelope,
typical and harsh sensing, CVaR, 6 free gains, 6 s flights at 100 Hz) with its training split
drawn at N members. For each N: the value and reverse-mode gradient of the training cost with
the gains shared by every member (today's objective) and with one copy per member
(``Objective.per_member``), compiled first, then timed in alternating rounds (median). Run once
per device count (``--devices``; several are XLA host devices, one per core, with the members
sharded over them, each count in its own subprocess).

    python experiments/benchmarks/ensemble_size.py [--members 20 64 256 1024] [--rounds 3]
        [--devices 1 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys

from timing import first_and_median  # this folder is on sys.path when run as a script


def measure(members: int, rounds: int) -> dict:
    import jax

    from hexajax import sharding
    from tuning import config, run

    cfg = config.build({"sensors": "typical", "envelope": {"train": members}})
    problem = run.setup(cfg)
    obj, z = problem.objectives["train"], problem.z0
    if jax.device_count() > 1:
        ens = obj.ensemble
        placed = sharding.shard_members((ens.scenario, ens.keys))
        obj = dataclasses.replace(
            obj, ensemble=dataclasses.replace(ens, scenario=placed[0], keys=placed[1])
        )
    calls = {
        "shared": lambda: obj.value_and_grad(z, "reverse"),
        "per_member": lambda: dataclasses.replace(obj, per_member=True).value_and_grad(
            z, "reverse"
        ),
    }
    first, median = first_and_median(calls, rounds)
    # Both forms give one gradient (to rounding): the copies only move where the sum happens.
    (_, g1), (_, g2) = calls["shared"](), calls["per_member"]()
    diff = max(float(abs(a - b).max()) for a, b in zip(jax.tree.leaves(g1), jax.tree.leaves(g2)))
    scale = max(float(abs(a).max()) for a in jax.tree.leaves(g1))
    return dict(
        devices=jax.device_count(),
        members=members,
        free=problem.space.size,
        steps=round(cfg.flight.duration / cfg.flight.dt),
        rounds=rounds,
        step_s={k: round(v, 3) for k, v in median.items()},
        per_member_step_s={k: round(v / members * 1e3, 3) for k, v in median.items()},
        per_member_over_shared=round(median["per_member"] / median["shared"], 3),
        gradient_rel_diff=float(f"{diff / scale:.2e}"),
        first_call_s=first,
    )


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--members", type=int, nargs="+", default=[20, 64, 256, 1024])
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--devices", type=int, nargs="+", default=[1, 2])
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        for n in args.members:
            print(json.dumps(measure(n, args.rounds)), flush=True)
        return
    from hexajax import sharding

    for d in args.devices:
        cmd = [
            sys.executable,
            __file__,
            "--child",
            "--rounds",
            str(args.rounds),
            "--members",
            *map(str, args.members),
        ]
        subprocess.run(cmd, env=sharding.host_devices_env(d), check=True)


if __name__ == "__main__":
    main()
