"""Batch tuning throughput: K variants in one vmapped optimiser run against one variant.

The quick preset's job (20 training members × 600 steps, adam, 6 free gains) on K vehicle
variants (masses spread ±25 % around the Firefly's) for ``--steps`` steps. Each K runs in a fresh
subprocess; reported per K: the first step (compile + one step), the search time of the other
steps, and the whole job (setup, search, final evaluations and report). Prints one JSON line
per K and the ratios to K = 1.

    python experiments/benchmarks/batch_tuning.py [--sizes 1 64] [--steps 10]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def child(k: int, steps: int) -> dict:
    import numpy as np
    import pandas as pd

    from tuning import batch, config, variants

    d = Path(tempfile.mkdtemp())
    masses = np.linspace(1.15, 1.9, k) if k > 1 else [1.53]
    (d / "v.csv").write_text(
        "name,mass\n" + "".join(f"v{i},{m:.4f}\n" for i, m in enumerate(masses))
    )
    cfg = config.build({"optimizer": {"iterations": steps, "eval_every": 5}}, preset="quick")
    start = time.perf_counter()
    rows, vehicles = variants.read(d / "v.csv")
    batch.tune_batch(cfg, rows, vehicles, d / "out", progress=False)
    total = time.perf_counter() - start
    h = pd.read_csv(d / "out" / "history.csv")
    first = float(h.loc[h["step"] == 1, "wall_s"].iloc[0])
    last = float(h["wall_s"].max())
    return dict(
        variants=k,
        steps=steps,
        job_s=round(total, 2),
        first_step_s=round(first, 2),
        search_after_first_s=round(last - first, 2),
        per_step_s=round((last - first) / max(steps - 1, 1), 3),
    )


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[1, 64])
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--child", type=int, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child, args.steps)))
        return
    results = []
    for k in args.sizes:
        r = subprocess.run(
            [sys.executable, __file__, "--child", str(k), "--steps", str(args.steps)],
            capture_output=True,
            text=True,
            check=True,
        )
        results.append(json.loads(r.stdout.strip().splitlines()[-1]))
        print(json.dumps(results[-1]), flush=True)
    base = results[0]
    for r in results[1:]:
        print(
            f"K = {r['variants']}: job {r['job_s'] / base['job_s']:.2f}x, steps after the "
            f"first {r['search_after_first_s'] / base['search_after_first_s']:.2f}x the "
            f"K = {base['variants']} run"
        )


if __name__ == "__main__":
    main()
