"""Noise-aware tuning: tracking against motor activity with `typical` sensors.

Tunes the quick preset with `typical` sensors at several activity weights (train and validation
on typical, test on unseen seeds of typical and of harsh), then flies the paper's gains, the
stabilised start (B̂⁻¹ = 0.2 Î) and every tuned point on the same test members. Writes
``tradeoff.csv``, ``tradeoff.md`` and ``tradeoff.png`` to ``--out`` and prints the table; for
every tuned gain within 10 % of a bound it also evaluates the training cost 20 % beyond that
bound (is the bound binding?).

    python experiments/sensor_tradeoff.py [--weights 0 30 100 300 1000 3000 10000]
        [--out runs/tradeoff] [--robust] [--reuse]

``--robust`` adds a point trained and validated on typical and harsh sensors (default weight);
``--reuse`` keeps the tuned gains of runs already in ``--out`` (an incremental study).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np
import pandas as pd

from hexajax import plotting, tunable
from hexajax.control import TDC, TDCGains
from tuning import config as tune_config
from tuning import run
from tuning.objective import POST
from tuning.params import gain_path

plt = plotting.plt


def _test_figures(problem, gains) -> dict:
    """Mean post-fault tracking cost [deg² s], motor activity and crashes per sensor preset of
    the test split for ``gains`` (any gains: the paper's may lie outside the tuning bounds)."""
    _, _, m = problem.objectives["test"].evaluate_controller(TDC(gains))
    rows = problem.ensembles["test"].rows
    out = {}
    for preset in dict.fromkeys(rows["sensors"]):
        idx = np.flatnonzero(rows["sensors"].to_numpy() == preset)
        out[preset] = dict(
            tracking=float(np.nanmean(np.asarray(m.tracking_cost_deg2s)[idx, POST])),
            activity=float(np.mean(np.asarray(m.motor_activity)[idx, 0])),
            crashes=int(np.sum(np.asarray(m.crashed)[idx])),
            members=len(idx),
        )
    return out


def _bound_checks(problem, gains) -> list[dict]:
    """Training cost at the tuned gains and with each gain that sits within 10 % of a bound moved
    20 % beyond it (one axis at a time)."""
    space, obj = problem.space, problem.objectives["train"]
    base = float(obj.evaluate_controller(TDC(gains))[0])
    checks = []
    for n in space.names:
        lo, hi = space.bounds(n)
        path = gain_path(n)
        g = np.asarray(tunable.get(gains, path), dtype=float)
        for axis in range(2):
            for edge, beyond in ((lo[axis], 0.8), (hi[axis], 1.2)):
                if abs(np.log(g[axis] / edge)) < 0.1:
                    moved = g.copy()
                    moved[axis] = edge * beyond
                    trial = tunable.replace(gains, path, moved)
                    cost = float(obj.evaluate_controller(TDC(trial))[0])
                    checks.append(
                        dict(
                            gain=n,
                            axis=("roll", "pitch")[axis],
                            at=float(g[axis]),
                            bound=float(edge),
                            beyond=float(moved[axis]),
                            train_cost=base,
                            train_cost_beyond=cost,
                        )
                    )
    return checks


def _gains_text(g: TDCGains) -> str:
    def pair(name):
        v = np.asarray(getattr(g, name), dtype=float)
        return f"{v[0]:.3g}/{v[1]:.3g}"

    return f"ω_n {pair('omega_n')}, ζ {pair('zeta')}, B̂⁻¹ {pair('b_hat_inv')}"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--weights",
        type=float,
        nargs="+",
        default=[0.0, 30.0, 100.0, 300.0, 1000.0, 3000.0, 10000.0],
    )
    p.add_argument("--out", default="runs/tradeoff")
    p.add_argument("--iterations", type=int, default=120)
    p.add_argument("--robust", action="store_true")
    p.add_argument("--reuse", action="store_true")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    rows, checks = [], []
    base_cfg = tune_config.build(
        {"preset": "quick", "sensors": "typical", "optimizer": {"iterations": args.iterations}}
    )
    problem = run.setup(base_cfg)
    references = {
        "paper gains (B̂⁻¹ = Î)": TDCGains.paper(problem.vehicle),
        "start: paper, B̂⁻¹ = 0.2 Î": base_cfg.start,
    }
    for name, gains in references.items():
        rows.append(
            dict(
                point=name,
                weight=np.nan,
                gains=_gains_text(gains),
                **_flatten(_test_figures(problem, gains)),
            )
        )
        print(rows[-1], flush=True)
    default_weight = tune_config.CostWeights().activity
    points = [(f"tuned, w_activity = {w:g}", w, f"activity_{w:g}", {}) for w in args.weights]
    if args.robust:
        both = {"sensors": ["typical", "harsh"]}
        points.append(
            (
                f"tuned on typical + harsh, w_activity = {default_weight:g}",
                default_weight,
                "robust",
                {"train": both, "validation": both},
            )
        )
    for name, w, folder, splits in points:
        cfg = tune_config.build(
            splits  # merged key by key over the quick preset's splits
            | {
                "preset": "quick",
                "sensors": "typical",
                "weights": {"activity": w},
                "optimizer": {"iterations": args.iterations},
            }
        )
        run_dir = out / folder
        if not (args.reuse and (run_dir / "summary.json").exists()):
            run.tune(cfg, run_dir, force=True, progress=False)
        summary = json.loads((run_dir / "summary.json").read_text())
        tuned = json.loads((run_dir / "gains.json").read_text())["tuned"]
        gains = dataclasses.replace(
            cfg.start,
            **{
                k: np.array([v["roll"], v["pitch"]])
                for k, v in tuned.items()
                if k in ("omega_n", "zeta", "b_hat_inv", "tau")
            },
        )
        problem_w = run.setup(cfg)
        rows.append(
            dict(
                point=name,
                weight=w,
                gains=_gains_text(gains),
                wall_s=summary["wall_s"],
                **_flatten(_test_figures(problem, gains)),
            )
        )
        print(rows[-1], flush=True)
        checks += [dict(weight=w, point=name, **c) for c in _bound_checks(problem_w, gains)]
    frame = pd.DataFrame(rows)
    frame.to_csv(out / "tradeoff.csv", index=False)
    pd.DataFrame(checks).to_csv(out / "bound_checks.csv", index=False)
    text = _markdown(frame, pd.DataFrame(checks))
    (out / "tradeoff.md").write_text(text)
    plotting.save(_figure(frame), out / "tradeoff.png")
    print(text)


def _flatten(figures: dict) -> dict:
    return {f"{preset}_{k}": v for preset, d in figures.items() for k, v in d.items()}


def _markdown(frame: pd.DataFrame, checks: pd.DataFrame) -> str:
    lines = [
        "| point | gains (roll/pitch) | typical: tracking [deg² s] | typical: activity | "
        "typical: crashes | harsh: tracking | harsh: activity | harsh: crashes |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for _, r in frame.iterrows():
        lines.append(
            f"| {r['point']} | {r['gains']} | {r['typical_tracking']:.1f} | "
            f"{r['typical_activity']:.4f} | {r['typical_crashes']}/"
            f"{r['typical_members']} | {r['harsh_tracking']:.1f} | "
            f"{r['harsh_activity']:.4f} | {r['harsh_crashes']}/{r['harsh_members']} |"
        )
    if len(checks):
        lines += [
            "",
            "Gains within 10 % of a bound: training cost at the tuned point and 20 % "
            "beyond the bound (that gain only):",
            "",
            "| weight | gain | axis | tuned | bound | beyond | train cost | beyond |",
            "|---:|---|---|---:|---:|---:|---:|---:|",
        ]
        for _, c in checks.iterrows():
            lines.append(
                f"| {c['weight']:g} | {c['gain']} | {c['axis']} | {c['at']:.4g} | "
                f"{c['bound']:.4g} | {c['beyond']:.4g} | {c['train_cost']:.2f} | "
                f"{c['train_cost_beyond']:.2f} |"
            )
    return "\n".join(lines) + "\n"


def _figure(frame: pd.DataFrame):
    with plt.rc_context(plotting.STYLE):
        fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6))
        for ax, preset in zip(axes, ("typical", "harsh")):
            tuned = frame[frame["point"].str.startswith("tuned, w")]
            ax.plot(
                tuned[f"{preset}_activity"],
                tuned[f"{preset}_tracking"],
                "o",
                color="C0",
                label="tuned on typical (label: w_activity)",
            )
            for _, r in tuned.iterrows():
                ax.annotate(
                    f"{r['weight']:g}",
                    (r[f"{preset}_activity"], r[f"{preset}_tracking"]),
                    textcoords="offset points",
                    xytext=(4, 4),
                    fontsize=7,
                )
            others = frame[~frame["point"].str.startswith("tuned, w")]
            for (_, r), marker in zip(others.iterrows(), ("s", "^", "D")):
                ax.plot(
                    r[f"{preset}_activity"],
                    r[f"{preset}_tracking"],
                    marker,
                    color="C3",
                    label=r["point"],
                )
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("motor activity (RMS ΔΩ_cmd / Ω_max per step)")
            ax.set_ylabel("test tracking cost [deg² s]")
            ax.set_title(f"held-out test, {preset} sensors (tracking until a crash)")
        axes[0].legend(fontsize=7)
        fig.tight_layout()
    return fig


if __name__ == "__main__":
    main()
