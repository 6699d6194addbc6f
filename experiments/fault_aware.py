"""Fault-unaware vs fault-aware flight: the paper's §4 flight and a robustness sweep, side by side.

    python experiments/fault_aware.py [--out runs/fault_aware] [--sensors ideal typical]

1. The paper's flight (50 s; motor 3 F1 at 10 s, motor 1 F1 at 20 s, motor 4 F2 at 30 s) with
   the paper's TDC gains and three allocators: ``tdc`` (yaw-first scaling, rotor-by-rotor
   clipping, fault-unaware), ``tdc+wls`` (the constrained allocator, fault-unaware) and
   ``tdc+fdi`` (fault detection and isolation + the fault-aware constrained allocator).
   Reported per controller: the altitude lost after the third fault (10 m − lowest altitude
   in 30–50 s), the thrust kept there (lowest 1 s mean of vertical rotor thrust / weight), the
   roll and pitch
   RMS error per window, and the isolations (``paper_flight.csv``, ``paper_flight.png``).
2. A sweep (``hexajax.sweep``: the quick preset's axes, faults none, 1×F1, 1×F4, 2×F1 and 1×F2)
   of tdc, tdc+wls, tdc+fdi, pid and pid+fdi (with sensors: the INDI form for the TDC), once
   per sensor preset: success by fault class and the detector's isolation rate, median delay,
   false-alarm rate and missed rotors (``sweep_<sensors>.md``, the sweep's own tables under
   ``sweep-<sensors>/``).
3. False alarms: 300 fault-free flights per controller with the detector and manoeuvre (hold,
   ±5° steps), per sensor preset (``false_alarms_<sensors>.md``).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import jax
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

import hexajax as hj
from hexajax import plotting
from hexajax.control import make
from hexajax.sweep import config as sweep_config
from hexajax.sweep import results, runner

PAPER_SPECS = ("tdc", "tdc+wls", "tdc+fdi")
# With sensor latency the paper's command-form TDC is unstable at its own gains (README,
# "Sensors"): the INDI form of the same law is flown instead.
SWEEP_SPECS = {
    "ideal": ["tdc", "tdc+wls", "tdc+fdi", "pid", "pid+fdi"],
    "typical": ["indi", "indi+wls", "indi+fdi", "pid", "pid+fdi"],
}
SWEEP_FAULTS = ["none", "F1:*", "F4:*", "F1:*+F1:*", "F2:*:0.5"]
FALSE_ALARM_SEEDS = 25  # fault-free flights: 25 seeds × 4 turbulence levels × 3 masses


def paper_flight(out: Path) -> pd.DataFrame:
    vehicle = hj.VehicleParams.default()
    scenario = hj.Scenario.paper(vehicle)
    rows, traces = [], {}
    for spec in PAPER_SPECS:
        tr = hj.simulate(vehicle, make(spec, vehicle=vehicle), scenario, jax.random.PRNGKey(0))
        t = np.asarray(tr.t)
        z = np.asarray(tr.position)[:, 2]
        speed = np.asarray(tr.rotor_speed)
        thrust = vehicle.thrust_coeff * speed * np.abs(speed)
        q = np.asarray(tr.quaternion)
        cos_tilt = 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2)
        vertical = thrust.sum(axis=1) * cos_tilt / (vehicle.mass * vehicle.gravity)
        late = t >= 30.0
        window = int(round(1.0 / scenario.dt))
        lowest = np.convolve(vertical[late], np.ones(window) / window, mode="valid").min()
        m = tr.metrics
        row = dict(
            controller=spec,
            crashed=bool(m.crashed),
            altitude_loss_after_fault3_m=10.0 - float(z[late].min()),
            lowest_thrust_after_fault3=float(lowest),
            isolated_rotors=[i + 1 for i in range(6) if int(m.fdi_rotors) >> i & 1],
            isolation_delay_s=float(m.fdi_delay_s),
        )
        for w, (a, b) in enumerate(zip(np.asarray(m.t_start)[1:], np.asarray(m.t_end)[1:])):
            row[f"rms_{a:g}-{b:g}s_deg"] = float(max(m.roll_rms_deg[w + 1], m.pitch_rms_deg[w + 1]))
        rows.append(row)
        traces[spec] = (t, z, np.degrees(np.asarray(tr.euler)))
    table = pd.DataFrame(rows)
    table.to_csv(out / "paper_flight.csv", index=False)
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7), sharex=True)
    for spec, (t, z, euler) in traces.items():
        axes[0].plot(t, z, label=spec)
        axes[1].plot(t, euler[:, 0], label=spec)
        axes[2].plot(t, euler[:, 1], label=spec)
    for ax, label in zip(axes, ("altitude [m]", "roll [deg]", "pitch [deg]")):
        ax.set_ylabel(label)
        for onset in (10, 20, 30):
            ax.axvline(onset, color="0.7", lw=0.8, ls="--")
    axes[0].legend(loc="lower left", fontsize=8)
    axes[-1].set_xlabel("t [s] (faults at 10, 20, 30 s)")
    fig.tight_layout()
    plotting.save(fig, out / "paper_flight.png")
    return table


def sweep(out: Path, sensors: str) -> str:
    specs = SWEEP_SPECS.get(sensors, SWEEP_SPECS["typical"])
    cfg = sweep_config.build(
        {"controllers": specs, "axes": {"faults": SWEEP_FAULTS}}, preset="quick", sensors=sensors
    )
    frame = runner.run(cfg, out / f"sweep-{sensors}", force=True, progress=False)
    frame = results.add_success(frame, cfg.success_rms_deg)
    feasible = frame[frame["feasible"]]
    success, crashed = (
        feasible.pivot_table(
            index="fault_class", columns="controller", values=v, aggfunc="mean", sort=False
        )[specs]
        for v in ("success", "crashed")
    )
    lines = [
        f"### Sweep, `{sensors}` sensing: success rate (crash rate) of the feasible "
        f"members ({len(frame):,} flights, quick preset axes)",
        "",
        "| fault class | " + " | ".join(specs) + " |",
        "|---|" + "---:|" * len(specs),
    ]
    for fc, r in success.iterrows():
        cells = [f"{r[c]:.3f} ({crashed.loc[fc, c]:.2f})" for c in specs]
        lines.append(f"| {fc} | " + " | ".join(cells) + " |")
    detection = results.fdi_table(frame)
    lines += [
        "",
        "| controller | fault class | members | isolated | median delay [s] | "
        "false-alarm rate | missed rotors |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for _, r in detection.iterrows():
        delay = "—" if math.isnan(r["median_delay_s"]) else f"{r['median_delay_s']:.2f}"
        lines.append(
            f"| {r['controller']} | {r['fault_class']} | {int(r['members'])} | "
            f"{r['isolated']:.3f} | {delay} | {r['false_alarm_rate']:.3f} | "
            f"{int(r['missed'])} |"
        )
    return "\n".join(lines) + "\n"


def false_alarms(out: Path, sensors: str) -> str:
    """Fault-free flights only, hovering and flying the tuning manoeuvre's ±5° steps."""
    specs = [s for s in SWEEP_SPECS.get(sensors, SWEEP_SPECS["typical"]) if "+fdi" in s]
    lines = [
        f"### False alarms, `{sensors}` sensing, fault-free flights",
        "",
        "| controller | manoeuvre | flights | with a false alarm | rate |",
        "|---|---|---:|---:|---:|",
    ]
    for manoeuvre in ("hold", "steps"):
        cfg = sweep_config.build(
            {
                "controllers": specs,
                "manoeuvre": manoeuvre,
                "axes": {"faults": ["none"], "seeds": FALSE_ALARM_SEEDS},
            },
            preset="quick",
            sensors=sensors,
        )
        frame = runner.run(
            cfg, out / f"false-alarms-{sensors}-{manoeuvre}", force=True, progress=False
        )
        for spec, f in frame.groupby("controller", sort=False):
            alarms = int((f["fdi_false_alarms"] > 0).sum())
            lines.append(f"| {spec} | {manoeuvre} | {len(f)} | {alarms} | {alarms / len(f):.3f} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="runs/fault_aware")
    p.add_argument("--sensors", nargs="+", default=["ideal", "typical"])
    p.add_argument(
        "--parts",
        nargs="+",
        default=["paper", "sweep", "false_alarms"],
        choices=("paper", "sweep", "false_alarms"),
    )
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if "paper" in args.parts:
        with pd.option_context("display.width", 200, "display.max_columns", 20):
            print(paper_flight(out).to_string(index=False))
    for part, fn in (("sweep", sweep), ("false_alarms", false_alarms)):
        if part in args.parts:
            for sensors in args.sensors:
                text = fn(out, sensors)
                (out / f"{part}_{sensors}.md").write_text(text)
                print(text, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
