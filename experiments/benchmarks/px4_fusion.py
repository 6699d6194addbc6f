"""One CMA-ES population of the PX4 example (examples/px4_tune.toml: PX4's controller on the
Typhoon H480 at 400 Hz) under three XLA settings, each in a fresh subprocess, alternating:

- ``fusion``: the console script's multi-output fusion (``hexajax.cli.xla_options``);
- ``fusion, old emitters``: the same with ``--xla_cpu_use_fusion_emitters=false``;
- ``no fusion``: ``HEXAJAX_MULTI_OUTPUT_FUSION=0`` (what the console script now does for a
  command that flies PX4's controller, ``hexajax.cli.flies_px4``).

Each prints the first call (its compile included) and the second (the run alone) of
``Objective.population`` on ``--train`` members and ``--popsize`` candidates.

    python experiments/benchmarks/px4_fusion.py [--train 16] [--popsize 8] [--rounds 1]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

from timing import cpu_model  # this folder is on sys.path when run as a script

ROOT = Path(__file__).resolve().parents[2]

CHILD = """
import json, sys, time
from hexajax import cli
cli.xla_options()  # multi-output fusion unless HEXAJAX_MULTI_OUTPUT_FUSION=0
import numpy as np
from hexajax.userfiles import load_toml
from tuning import config, run
raw = load_toml("examples/px4_tune.toml")
raw["envelope"].update(train=int(sys.argv[1]), validation=16, train_corners=False)
problem = run.setup(config.build(raw))
z0 = np.asarray(problem.space.flatten(problem.z0))
pop = int(sys.argv[2])
step = 0.01 * np.random.default_rng(0).standard_normal((pop, z0.size))
zs = problem.space.unflatten(z0 + step)
times = []
for _ in range(2):
    start = time.perf_counter()
    np.asarray(problem.objectives["train"].population(zs))
    times.append(round(time.perf_counter() - start, 2))
print(json.dumps(dict(first_s=times[0], second_s=times[1])))
"""

SETTINGS = {
    "fusion": {},
    "fusion, old emitters": {"XLA_FLAGS": "--xla_cpu_use_fusion_emitters=false"},
    "no fusion": {"HEXAJAX_MULTI_OUTPUT_FUSION": "0"},
}


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--train", type=int, default=16)
    p.add_argument("--popsize", type=int, default=8)
    p.add_argument("--rounds", type=int, default=1)
    args = p.parse_args()
    print(f"# {cpu_model()}; {args.train} members x {args.popsize} candidates, 400 Hz")
    for r in range(args.rounds):
        for name, extra in SETTINGS.items():
            env = dict(os.environ, PYTHONPATH=str(ROOT))
            env.pop("HEXAJAX_MULTI_OUTPUT_FUSION", None)
            env.update(extra)
            proc = subprocess.run(
                [sys.executable, "-c", CHILD, str(args.train), str(args.popsize)],
                env=env,
                cwd=ROOT,
                capture_output=True,
                text=True,
            )
            lines = proc.stdout.strip().splitlines()
            if proc.returncode or not lines:
                sys.exit(f"{name}: {proc.stderr.strip()[-800:]}")
            print(json.dumps(dict(round=r, setting=name, **json.loads(lines[-1]))), flush=True)


if __name__ == "__main__":
    main()
