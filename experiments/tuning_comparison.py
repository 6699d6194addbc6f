"""Gradient descent (adam through the rollouts) vs CMA-ES vs random search, at equal rollout
budget and at equal wall time.

    python experiments/tuning_comparison.py [--preset quick] [--seeds 0 1 2] [--out DIR]
        [--free omega_n zeta b_hat_inv tau outer.climb_kp ...] [--controller tdc]
        [--equal-wall]

Each method runs ``hexajax tune``'s job on the same preset, ensembles and budget (iterations ×
training members rollouts) for every seed. ``--equal-wall`` adds CMA-ES and random-search runs
(``cmaes@wall``, ``random@wall``) that stop after the search time adam needed on that seed,
first step (the compile) excluded on both sides. Writes ``comparison.csv`` (one row per method
and seed: rollouts, search time without the first step, compile, train/validation/test cost of
the validation-selected gains, and the search time adam needed to reach the method's final
validation cost), ``curves.csv`` (validation cost vs rollouts and time), ``comparison.png`` and
prints a table.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from hexajax import plotting
from tuning import config, run

METHODS = ("adam", "cmaes", "random")
WALL_ITERATIONS = 20  # × the preset's iterations: a rollout budget the wall-time stop ends first


def _search_s(history: pd.DataFrame) -> tuple[float, float]:
    """(search seconds after the first step, first-step seconds: compile + one step)."""
    first = float(history.loc[history["step"] == 1, "wall_s"].iloc[0])
    return float(history["wall_s"].iloc[-1]) - first, first


def _time_to_reach(history: pd.DataFrame, target: float) -> float:
    """Search seconds (first step excluded) after which the best validation cost so far is at
    most ``target`` (nan: never)."""
    v = history.dropna(subset=["val_cost"])
    v = v[v["step"] > 0]
    hit = v[v["val_cost"].cummin() <= target * (1 + 1e-9)]
    first = float(history.loc[history["step"] == 1, "wall_s"].iloc[0])
    return float(hit["wall_s"].iloc[0]) - first if len(hit) else np.nan


def run_one(out, args, method, seed, budget=None) -> tuple[dict, pd.DataFrame]:
    name = method if budget is None else f"{method}@wall"
    table = {"free": args.free} if args.free else {}
    if budget is not None:
        base = config.build(table, preset=args.preset, controller=args.controller)
        table["optimizer"] = {"iterations": base.optimizer.iterations * WALL_ITERATIONS}
    cfg = config.build(
        table, preset=args.preset, method=method, seed=seed, controller=args.controller
    )
    d = out / f"{name}-seed{seed}"
    summary = run.tune(cfg, d, force=True, progress=False, wall_budget_s=budget)
    history = pd.read_csv(d / "history.csv")
    search_s, first_s = _search_s(history)
    row = dict(
        method=name,
        seed=seed,
        free_scalars=sum(len(x) for x in run.setup(cfg).space.lo),
        rollouts=summary["rollouts"],
        steps=summary["iterations"],
        search_s=round(search_s, 2),
        first_step_s=round(first_s, 2),
        **{f"start_{k}": v for k, v in summary["baseline"].items()},
        **{f"tuned_{k}": v for k, v in summary["tuned"].items()},
    )
    print(
        f"{name} seed {seed}: test {row['tuned_test_cost']:.2f} (start "
        f"{row['start_test_cost']:.2f}), {search_s:.0f} s + {first_s:.0f} s first step, "
        f"{row['rollouts']} rollouts",
        file=sys.stderr,
        flush=True,
    )
    return row, history.assign(method=name, seed=seed)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="quick", choices=tuple(config.PRESETS))
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--free", nargs="+", help="free gains (default: the preset's)")
    p.add_argument("--controller", default="tdc", choices=config.CONTROLLERS)
    p.add_argument(
        "--equal-wall",
        action="store_true",
        help="add CMA-ES and random search stopped at adam's search time",
    )
    p.add_argument("--out", default="runs/tuning-comparison")
    args = p.parse_args(argv)
    out = Path(args.out)
    rows, curves = [], []
    for seed in args.seeds:
        for method in METHODS:
            row, history = run_one(out, args, method, seed)
            rows.append(row)
            curves.append(history)
            if method == "adam":
                adam = history
                budget = row["search_s"]
        if args.equal_wall:
            for method in METHODS[1:]:
                row, history = run_one(out, args, method, seed, budget)
                rows.append(row)
                curves.append(history)
        for row in rows:
            if row["seed"] == seed:
                row["adam_s_to_reach"] = round(_time_to_reach(adam, row["tuned_val_cost"]), 2)
    table = pd.DataFrame(rows)
    table.to_csv(out / "comparison.csv", index=False)
    curves = pd.concat(curves, ignore_index=True)
    curves.to_csv(out / "curves.csv", index=False)
    _figure(curves, out / "comparison.png")
    cols = [
        "tuned_test_cost",
        "tuned_val_cost",
        "search_s",
        "first_step_s",
        "rollouts",
        "adam_s_to_reach",
    ]
    summary = table.groupby("method", sort=False)[cols].agg(["mean", "min", "max"])
    print(summary.round(2).to_string())
    return 0


def _figure(curves, path):
    plt = plotting.plt
    methods = list(dict.fromkeys(curves["method"]))
    with plt.rc_context(plotting.STYLE):
        fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.2), sharey=True)
        for k, method in enumerate(methods):
            for seed, c in curves[curves["method"] == method].groupby("seed"):
                first = float(c.loc[c["step"] == 1, "wall_s"].iloc[0])  # compile + one step
                c = c.dropna(subset=["val_cost"])
                best = c["val_cost"].cummin()
                label = method if seed == curves["seed"].min() else None
                axes[0].plot(c["rollouts"], best, color=f"C{k}", alpha=0.8, label=label)
                axes[1].plot((c["wall_s"] - first).clip(lower=0), best, color=f"C{k}", alpha=0.8)
        axes[0].set_yscale("log")
        axes[0].set_xscale("symlog", linthresh=100)
        axes[0].set_xlim(left=0)
        axes[0].set_xlabel("rollouts of the training ensemble")
        axes[1].set_xlabel("search time after the first step [s]")
        axes[0].set_ylabel("best validation cost so far [deg² s]")
        axes[0].legend(fontsize=7)
        fig.tight_layout()
    plotting.save(fig, path)


if __name__ == "__main__":
    sys.exit(main())
