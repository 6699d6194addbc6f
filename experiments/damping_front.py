"""The damping front of the README's robust tune: ideal-sensing tracking against fault-free
overshoot and the harsh-sensing tail, one tune per overshoot bound.

Each point is ``hexajax tune --controller indi --sensors typical`` (the README's command for
gains to fly) with ``[objective] max_overshoot_pct`` set to one bound (0: no bound; 30.9 %: the
Level 1 damping of the default, tuning/config.py). The bound is traced in the compiled cost
(tuning/objective.py, ``Weighting``), so every point after the first reuses the first one's
compiled gradient: the points differ in their search alone. For each point it reports the
handling flight (overshoot, bandwidth; gains.json ``handling``), its own certificate (pass
rate, crashes, the harsh-sensing members' 90th percentile of post-fault RMS), and the same
gains on ideal sensing (``hexajax certify --gains RUN/gains.json --sensors ideal --members 256
--seed 1``: median post-fault tracking against the paper's TDC on the same members, issue 32
item 6's ratio). Writes ``front.csv``, ``front.md`` and ``front.png`` into ``--out``.

    python experiments/damping_front.py [--bounds 0 40 30.9 25 20] [--out runs/front] [--reuse]
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import time
from pathlib import Path

from hexajax.cli import xla_options

xla_options()  # the console script's XLA settings (a device per core, multi-output fusion)

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from hexajax import gains_file, plotting  # noqa: E402
from hexajax.control import make  # noqa: E402
from hexajax.ensemble import Flight  # noqa: E402
from hexajax.io import markdown_table  # noqa: E402
from tuning import certify, envelope, run  # noqa: E402
from tuning import config as tune_config  # noqa: E402

plt = plotting.plt
IDEAL = dataclasses.replace(envelope.DEFAULT, sensors=("ideal",))
FLIGHT = Flight()  # hexajax certify's flight


def _tune(bound: float, controller: str, out: Path, reuse: bool):
    raw = {"sensors": "typical", "controller": controller}
    raw["objective"] = {"max_overshoot_pct": bound}
    cfg = tune_config.build(raw)
    target = out / f"{controller}-bound{bound:g}"
    if not (reuse and (target / "summary.json").is_file()):
        start = time.perf_counter()
        summary = run.tune(cfg, target, force=True, progress=False)
        summary["wall_total_s"] = time.perf_counter() - start
        (target / "summary.json").write_text(json.dumps(summary, indent=2))
    summary = json.loads((target / "summary.json").read_text())
    tuned = gains_file.read(target / "gains.json", make(controller, vehicle=cfg.vehicle))
    return cfg, tuned, summary, target


def _ideal_median(controller, vehicle, members: int, gains_path=None) -> float:
    """Median post-fault tracking [deg² s] on ideal sensing, with the tuned sensor gains
    flown as ``hexajax certify --gains`` flies them."""
    adjust = None
    if gains_path is not None:
        sensor_gains = gains_file.sensor_gains(gains_path, dt=FLIGHT.dt)
        adjust = functools.partial(gains_file.with_sensor_gains, gains=sensor_gains)
    table = certify.certify(
        controller, vehicle, IDEAL, n=members, seed=1, flight=FLIGHT, adjust=adjust
    ).table
    return float(table[table["feasible"]]["tracking_deg2s"].median())


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--controller", default="indi", choices=("tdc", "indi"))
    p.add_argument("--bounds", type=float, nargs="+", default=[30.9, 0.0, 40.0, 25.0, 20.0])
    p.add_argument("--ideal-members", type=int, default=256)
    p.add_argument("--out", default="runs/front")
    p.add_argument("--reuse", action="store_true")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, paper = [], None
    for bound in args.bounds:
        cfg, tuned, summary, target = _tune(bound, args.controller, out, args.reuse)
        if paper is None:  # the paper's TDC on the same ideal members: the ratio's reference
            paper = _ideal_median(make("tdc", vehicle=cfg.vehicle), cfg.vehicle, args.ideal_members)
        ideal = _ideal_median(tuned, cfg.vehicle, args.ideal_members, target / "gains.json")
        members = pd.read_csv(target / "certificate" / "members.csv")
        harsh = members[members["feasible"] & (members["sensors"] == "harsh")]
        worst_axis = np.maximum(harsh["roll_rms_deg"], harsh["pitch_rms_deg"])
        handling = json.loads((target / "gains.json").read_text())["handling"]["tuned"]
        cert = summary["certificate"]
        row = dict(
            max_overshoot_pct=bound,
            overshoot_roll_pct=handling["roll"]["overshoot_pct"],
            overshoot_pitch_pct=handling["pitch"]["overshoot_pct"],
            bandwidth_roll=handling["roll"]["bandwidth_rad_s"],
            bandwidth_pitch=handling["pitch"]["bandwidth_rad_s"],
            test_cost=round(float(summary["tuned"]["test_cost"]), 1),
            pass_rate=round(float(cert["pass_rate"]), 4),
            crashes=int(cert["crashes"]),
            harsh_p90_rms_deg=round(float(np.quantile(worst_axis, 0.9)), 2),
            ideal_median=round(ideal, 1),
            paper_ideal_median=round(paper, 1),
            ideal_ratio=round(paper / ideal, 2),
            tune_wall_s=round(float(summary.get("wall_total_s", summary["wall_s"])), 1),
        )
        rows.append(row)
        print(json.dumps(row), flush=True)
    frame = pd.DataFrame(rows)
    frame.to_csv(out / "front.csv", index=False)
    (out / "front.md").write_text(markdown_table(frame))
    fig, ax = plt.subplots(figsize=(6.0, 3.8))
    line = frame.sort_values("overshoot_roll_pct")
    ax.plot(line["overshoot_roll_pct"], line["ideal_ratio"], "o-")
    for _, r in frame.iterrows():
        label = "no bound" if not r["max_overshoot_pct"] else f"{r['max_overshoot_pct']:g} %"
        ax.annotate(label, (r["overshoot_roll_pct"], r["ideal_ratio"]), fontsize=8)
    ax.axvline(tune_config.LEVEL1_OVERSHOOT_PCT, color="k", ls=":", lw=1)
    ax.axhline(3.0, color="k", ls="--", lw=1)
    ax.set_xlabel("handling flight: roll overshoot [%]")
    ax.set_ylabel("ideal sensing: paper TDC / tuned median tracking")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    plotting.save(fig, out / "front.png")


if __name__ == "__main__":
    main()
