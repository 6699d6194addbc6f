"""Gradient descent (adam through the rollouts) vs CMA-ES vs random search at equal rollout budget.

    python experiments/tuning_comparison.py [--preset quick] [--seeds 0 1 2] [--out DIR]

Each method runs ``hexajax tune``'s job on the same preset, ensembles and budget (iterations ×
training members rollouts) for every seed; writes ``comparison.csv`` (one row per method and
seed: rollouts, wall time, train/validation/test cost of the validation-selected gains),
``curves.csv`` (validation cost vs rollouts), ``comparison.png`` and prints a table.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

from hexajax import plotting
from tuning import config, run

METHODS = ("adam", "cmaes", "random")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="quick", choices=tuple(config.PRESETS))
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--out", default="runs/tuning-comparison")
    args = p.parse_args(argv)
    out = Path(args.out)
    rows, curves = [], []
    for seed in args.seeds:
        for method in METHODS:
            cfg = config.build(preset=args.preset, method=method, seed=seed)
            summary = run.tune(cfg, out / f"{method}-seed{seed}", force=True, progress=False)
            rows.append(dict(method=method, seed=seed, rollouts=summary["rollouts"],
                             steps=summary["iterations"], wall_s=summary["wall_s"],
                             **{f"start_{k}": v for k, v in summary["baseline"].items()},
                             **{f"tuned_{k}": v for k, v in summary["tuned"].items()}))  # fmt: skip
            history = pd.read_csv(out / f"{method}-seed{seed}" / "history.csv")
            v = history.dropna(subset=["val_cost"])
            curves += [dict(method=method, seed=seed, rollouts=r, val_cost=c)
                       for r, c in zip(v["rollouts"], v["val_cost"])]  # fmt: skip
            print(f"{method} seed {seed}: test {summary['tuned']['test_cost']:.2f} "
                  f"(start {summary['baseline']['test_cost']:.2f}), {summary['wall_s']:.0f} s",
                  file=sys.stderr)  # fmt: skip
    table = pd.DataFrame(rows)
    table.to_csv(out / "comparison.csv", index=False)
    pd.DataFrame(curves).to_csv(out / "curves.csv", index=False)
    _figure(pd.DataFrame(curves), table, out / "comparison.png")
    cols = ["tuned_train_cost", "tuned_val_cost", "tuned_test_cost", "wall_s", "rollouts"]
    summary = table.groupby("method", sort=False)[cols].agg(["mean", "min", "max"])
    print(summary.round(2).to_string())
    return 0


def _figure(curves, table, path):
    plt = plotting.plt
    with plt.rc_context(plotting.STYLE):
        fig, ax = plt.subplots(figsize=(5.0, 3.2))
        for k, method in enumerate(METHODS):
            for seed, c in curves[curves["method"] == method].groupby("seed"):
                best = c["val_cost"].cummin()
                ax.plot(c["rollouts"], best, color=f"C{k}", alpha=0.8,
                        label=method if seed == curves["seed"].min() else None)  # fmt: skip
        ax.set_yscale("log")
        ax.set_xlabel("rollouts of the training ensemble")
        ax.set_ylabel("best validation cost so far [deg² s]")
        ax.legend()
        fig.tight_layout()
    plotting.save(fig, path)


if __name__ == "__main__":
    sys.exit(main())
