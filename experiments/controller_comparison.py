"""A fair controller comparison: PID, TDC and INDI-form TDC, each tuned with the same ensemble,
budget and seeds, then flown on held-out faults and in a robustness sweep.

For every controller and seed: ``hexajax tune --preset quick --controller KIND`` with its
attitude gains free (PID: angle, rate, integral; TDC and INDI: ω_n, ζ, B̂⁻¹, τ — on roll and
pitch), the same train/validation/test members, the same 120 adam steps. Then a quick sweep
(every single and double F1 failure, F2 at 50 %, four turbulence levels, two gusts; a fault
set the tuner never saw) flies the paper's and the tuned gains of each controller. Writes
``tuned.csv`` (one row per controller and seed: held-out test cost, crashes, recovery, motor
activity), ``success_by_class.csv`` (sweep success rate by fault class and controller),
``comparison.md`` and ``comparison.png`` to ``--out``.

    python experiments/controller_comparison.py [--out runs/controller_comparison]
        [--seeds 0 1 2] [--sensors ideal] [--reuse]

``--reuse`` keeps tuning runs already finished in ``--out``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd

from hexajax import plotting
from hexajax.sweep import config as sweep_config
from hexajax.sweep import sweep
from tuning import config as tune_config
from tuning.run import tune

plt = plotting.plt
KINDS = ("pid", "tdc", "indi")
FREE = {
    "pid": ["angle_gain", "rate_gain", "integral_gain"],
    "tdc": ["omega_n", "zeta", "b_hat_inv", "tau"],
    "indi": ["omega_n", "zeta", "b_hat_inv", "tau"],
}


def tune_one(out: Path, kind: str, seed: int, sensors: str, reuse: bool) -> Path:
    run_dir = out / f"{kind}-seed{seed}"
    if not (reuse and (run_dir / "summary.json").exists()):
        cfg = tune_config.build(
            {"free": FREE[kind]}, preset="quick", seed=seed, sensors=sensors, controller=kind
        )
        tune(cfg, run_dir, force=True, progress=False)
    return run_dir


def tuned_row(run_dir: Path, kind: str, seed: int) -> dict:
    summary = json.loads((run_dir / "summary.json").read_text())
    test = pd.read_csv(run_dir / "scenarios.csv").query("split == 'test'")
    row = dict(controller=kind, seed=seed, members=len(test), wall_s=summary["wall_s"])
    for tag in ("start", "tuned"):
        recovered = test[f"recovery_s_{tag}"].notna()
        row |= {
            f"test_cost_{tag}": float(test[f"cost_{tag}"].mean()),
            f"tracking_{tag}": float(test[f"tracking_deg2s_{tag}"].mean()),
            f"crashes_{tag}": int(test[f"crashed_{tag}"].sum()),
            f"recovered_{tag}": float(recovered.mean()),
            f"median_recovery_s_{tag}": float(test.loc[recovered, f"recovery_s_{tag}"].median()),
            f"motor_activity_{tag}": float(test[f"motor_activity_{tag}"].mean()),
            f"at_limit_{tag}": float(test[f"saturated_fraction_{tag}"].mean()),
        }
    return row


def robustness_sweep(out: Path, runs: dict, sensors: str) -> pd.DataFrame:
    """Success rate by fault class of the paper's and the tuned gains of every controller."""
    controllers = list(KINDS) + [f"{k}:{d / 'gains.json'}" for k, d in runs.items()]
    cfg = sweep_config.build(
        {"controllers": controllers}, preset="quick", base_dir=Path.cwd(), sensors=sensors
    )
    sweep(cfg, out / "sweep", force=True, progress=False)
    frame = pd.read_parquet(out / "sweep" / "results.parquet")
    frame["gains"] = np.where(frame["controller"].isin(KINDS), "paper", "tuned")
    frame["kind"] = frame["controller"].str.split("-").str[0]
    frame["worst_rms_deg"] = np.maximum(frame["roll_rms_deg"], frame["pitch_rms_deg"])
    table = frame.groupby(["fault_class", "kind", "gains"], sort=False).agg(
        members=("member", "size"),
        success_rate=("success", "mean"),
        crashes=("crashed", "sum"),
        controller_failures=("controller_failure", "sum"),
        median_worst_rms_deg=("worst_rms_deg", "median"),
    )
    return table.reset_index()


def figure(tuned: pd.DataFrame, classes: pd.DataFrame):
    with plt.rc_context(plotting.STYLE):
        fig, (a, b) = plt.subplots(1, 2, figsize=(9.0, 3.4))
        g = tuned.groupby("controller", sort=False)
        x = np.arange(len(g))
        for k, (tag, color) in enumerate((("start", "C3"), ("tuned", "C0"))):
            mean = g[f"test_cost_{tag}"].mean()
            a.bar(
                x + (k - 0.5) * 0.4,
                mean,
                0.4,
                color=color,
                label="paper gains" if tag == "start" else "tuned gains",
            )
            if len(tuned) > len(g):  # several seeds: their spread
                a.errorbar(
                    x + (k - 0.5) * 0.4,
                    mean,
                    yerr=[mean - g[f"test_cost_{tag}"].min(), g[f"test_cost_{tag}"].max() - mean],
                    fmt="none",
                    color="k",
                    lw=0.8,
                )
        a.set_xticks(x, list(g.groups))
        a.set_yscale("log")
        a.set_ylabel("held-out test cost [deg² s]")
        a.set_title("quick preset, same ensemble and budget")
        a.legend()
        tuned_only = classes[classes["gains"] == "tuned"]
        pivot = tuned_only.pivot(index="fault_class", columns="kind", values="median_worst_rms_deg")
        pivot = pivot[[k for k in KINDS if k in pivot]]
        pivot.plot.bar(ax=b, rot=20, color=["C2", "C0", "C1"][: pivot.shape[1]])
        b.set_yscale("log")
        b.set_ylabel("median post-fault RMS error,\nworse axis [deg] (tuned gains)")
        b.set_xlabel("")
        b.set_title("robustness sweep (unseen cases)")
        fig.tight_layout()
    return fig


def _markdown(tuned: pd.DataFrame, classes: pd.DataFrame, sensors: str) -> str:
    lines = [
        f"# Controller comparison (quick preset, sensors {sensors})",
        "",
        "| controller | seed | test cost paper → tuned [deg² s] | tracking tuned | crashes "
        "paper → tuned | recovered (tuned) | median recovery [s] | motor activity | "
        "at a limit | wall [s] |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in tuned.itertuples():
        lines.append(
            f"| {r.controller} | {r.seed} | {r.test_cost_start:.1f} → "
            f"{r.test_cost_tuned:.1f} | {r.tracking_tuned:.1f} | {r.crashes_start} → "
            f"{r.crashes_tuned} / {r.members} | {r.recovered_tuned:.0%} | "
            f"{r.median_recovery_s_tuned:.2f} | {r.motor_activity_tuned:.4f} | "
            f"{r.at_limit_tuned:.3f} | {r.wall_s:.0f} |"
        )
    lines += [
        "",
        "Sweep success rate by fault class, paper / tuned gains (median post-fault RMS attitude "
        "error of the worse axis with the tuned gains):",
        "",
        "| fault class | " + " | ".join(KINDS) + " |",
        "|---|" + "---:|" * len(KINDS),
    ]
    for fc, part in classes.groupby("fault_class", sort=False):
        cells = []
        for k in KINDS:
            s = part[part["kind"] == k].set_index("gains")["success_rate"]
            r = part[part["kind"] == k].set_index("gains")["median_worst_rms_deg"]
            cells.append(
                f"{s.get('paper', np.nan):.0%} / {s.get('tuned', np.nan):.0%} "
                f"({r.get('tuned', np.nan):.2f}°)"
            )
        lines.append(f"| {fc} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default="runs/controller_comparison")
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--sensors", default="ideal", choices=("ideal", "typical", "harsh"))
    p.add_argument("--reuse", action="store_true")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, runs = [], {}
    for seed in args.seeds:
        for kind in KINDS:
            run_dir = tune_one(out, kind, seed, args.sensors, args.reuse)
            rows.append(tuned_row(run_dir, kind, seed))
            runs.setdefault(kind, run_dir)  # the sweep flies the first seed's gains
            print(pd.DataFrame(rows[-1:]).to_string(index=False), flush=True)
    tuned = pd.DataFrame(rows)
    tuned.to_csv(out / "tuned.csv", index=False)
    classes = robustness_sweep(out, runs, args.sensors)
    classes.to_csv(out / "success_by_class.csv", index=False)
    text = _markdown(tuned, classes, args.sensors)
    (out / "comparison.md").write_text(text)
    plotting.save(figure(tuned, classes), out / "comparison.png")
    print(text)


if __name__ == "__main__":
    main()
