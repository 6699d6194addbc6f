"""Robust tuning over the default envelope: mean vs CVaR vs the blended default, against the
typical-only tune of the previous release and the paper's gains, all certified on the same
held-out envelope members.

Each point is a `hexajax tune --sensors typical` of one controller (tdc or indi): the default
envelope (typical and harsh sensing, inertia ×0.7–1.3, mass ×0.9–1.1, every single F1 and F2
fault, wind up to moderate turbulence; tuning/envelope.py) with the objective's risk set to
mean, cvar or blend, the CVaR tune with min–max rounds (``adversarial``: the adversary's
worst cases join the training set, tuning/minmax.py), CVaR on N training members
(``cvar_trainN``; the default is 32), and the same tune with
``envelope = false`` (train and validate on typical sensing only, the previous default).
Every point is then certified on ``--members`` fresh envelope draws plus the corners (seed 1:
members no tune saw), and searched by the adversary (``--adversary-starts``, seed 1).
Writes ``robust.csv``,
``robust.md``, ``tails.png`` (the cost distribution of each point: the tail a mean hides) and
each tune's directory into ``--out``.

    python experiments/robust_tuning.py [--controller tdc] [--members 1024] [--out runs/robust]
        [--risks mean cvar blend adversarial] [--reuse] [--adversary-starts 64]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import pandas as pd

from hexajax import gains_file, plotting
from hexajax.control import make
from hexajax.ensemble import Flight
from hexajax.io import markdown_table
from tuning import adversary, certify, envelope, run
from tuning import config as tune_config

plt = plotting.plt
IDEAL = dataclasses.replace(envelope.DEFAULT, sensors=("ideal",))
ADVERSARIAL = {"members": 8}  # the adversarial point's [adversarial] (defaults otherwise)


def _tune(point: str, controller: str, out: Path, reuse: bool):
    raw = {"sensors": "typical", "controller": controller}
    if point == "typical_only":
        raw["envelope"] = False
    elif point == "adversarial":  # CVaR (the default risk) with min–max rounds
        raw["adversarial"] = dict(ADVERSARIAL)
    elif point.startswith("cvar_train"):  # CVaR on a training split of another size
        raw["envelope"] = {"train": int(point.removeprefix("cvar_train"))}
    else:
        raw["objective"] = {"risk": point}
    cfg = tune_config.build(raw)
    target = out / f"{controller}-{point}"
    if reuse and (target / "summary.json").is_file():
        summary = json.loads((target / "summary.json").read_text())
    else:
        start = time.perf_counter()
        summary = run.tune(cfg, target, force=True, progress=False)
        summary["wall_total_s"] = time.perf_counter() - start
        (target / "summary.json").write_text(json.dumps(summary, indent=2))
    tuned = gains_file.read(target / "gains.json", make(controller, vehicle=cfg.vehicle))
    return cfg, tuned, summary


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--controller", default="tdc", choices=("tdc", "indi"))
    p.add_argument("--members", type=int, default=1024)
    p.add_argument("--risks", nargs="+", default=["mean", "cvar", "blend"])
    p.add_argument("--out", default="runs/robust")
    p.add_argument("--reuse", action="store_true")
    p.add_argument(
        "--ideal-members",
        type=int,
        default=256,
        help="draws of the ideal-sensing envelope flown by each point",
    )
    p.add_argument(
        "--adversary-starts",
        type=int,
        default=64,
        help="the adversarial search of each point (0: none)",
    )
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    flight = Flight(duration=6.0)
    points = {}
    for point in ["typical_only", *args.risks]:
        cfg, tuned, summary = _tune(point, args.controller, out, args.reuse)
        points[point] = (tuned, summary.get("wall_total_s", summary["wall_s"]))
    vehicle = cfg.vehicle
    points["paper"] = (make(args.controller, vehicle=vehicle), float("nan"))
    rows, tables = [], {}
    for name, (controller, wall) in points.items():
        cert = certify.certify(
            controller, vehicle, envelope.DEFAULT, n=args.members, seed=1, flight=flight
        )
        t = cert.table
        tables[name] = t
        ok = t[t["feasible"]]
        row = dict(
            point=name,
            tune_wall_s=round(wall, 1),
            certified=cert.certified,
            pass_rate=round(float(ok["passed"].mean()), 4),
            crashes=int(ok["crashed"].sum()),
            members=len(ok),
        )
        for preset in envelope.DEFAULT.sensors:
            part = ok[ok["sensors"] == preset]
            row[f"{preset}_crashes"] = int(part["crashed"].sum())
            row[f"{preset}_median_tracking"] = round(float(part["tracking_deg2s"].median()), 2)
        for band, (lo, hi) in {
            "inertia_0.7-0.85": (0.0, 0.85),
            "inertia_1.15-1.3": (1.15, 9.0),
        }.items():
            part = ok[(ok["inertia_scale"] >= lo) & (ok["inertia_scale"] < hi)]
            row[f"{band}_crashes"] = int(part["crashed"].sum())
        # Ideal sensing: how much of the paper's noise-free performance the robust gains keep.
        ideal = certify.certify(
            controller, vehicle, IDEAL, n=args.ideal_members, seed=1, flight=flight
        ).table
        ideal = ideal[ideal["feasible"]]
        row["ideal_crashes"] = int(ideal["crashed"].sum())
        row["ideal_median_tracking"] = round(float(ideal["tracking_deg2s"].median()), 2)
        if args.adversary_starts:
            found = certify.annotate(
                adversary.search(
                    controller,
                    vehicle,
                    envelope.DEFAULT,
                    flight,
                    adversary.Budget(starts=args.adversary_starts),
                    seed=1,
                ),
                vehicle,
            )
            row["adversary_crashes"] = int(found[found["feasible"]]["crashed"].sum())
            row["adversary_starts"] = args.adversary_starts
        costs = np.sort(ok["cost"].to_numpy())
        row["median_cost"] = round(float(np.median(costs)), 2)
        row["cvar10_cost"] = round(float(costs[-max(1, len(costs) // 10) :].mean()), 2)
        row["worst_cost"] = round(float(costs[-1]), 2)
        rows.append(row)
        print(json.dumps(row), flush=True)
    frame = pd.DataFrame(rows)
    frame.to_csv(out / f"robust-{args.controller}.csv", index=False)
    (out / f"robust-{args.controller}.md").write_text(markdown_table(frame))
    fig, ax = plt.subplots(figsize=(6.5, 4.0))
    styles = ["-", "--", "-.", ":", (0, (5, 1))]  # overlapping curves stay distinguishable
    for k, (name, t) in enumerate(tables.items()):
        costs = np.sort(t[t["feasible"]]["cost"].to_numpy())
        ax.plot(
            np.arange(1, len(costs) + 1) / len(costs),
            costs,
            label=name,
            linestyle=styles[k % len(styles)],
        )
    ax.set_yscale("log")
    ax.set_xlabel("share of controllable held-out members (sorted by cost)")
    ax.set_ylabel("member cost [deg² s]")
    ax.set_title(f"{args.controller}: held-out cost distribution over the default envelope")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    plotting.save(fig, out / f"tails-{args.controller}.png")


if __name__ == "__main__":
    main()
