"""The computation behind a tuning run's report: the start and tuned gains evaluated on every
split, member by member; the held-out flights and the handling steps they fly; what the result
is certified over; the verdict. tuning/report.py writes them."""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pandas as pd

from hexajax import handling, interrupt
from hexajax.analysis import fault_set_acai
from hexajax.rollout import member, simulate
from tuning.ensemble import SPLITS
from tuning.objective import POST


def evaluate(problem, z_flat: np.ndarray) -> dict:
    """{split: (mean cost, member costs, metrics)} with the real model."""
    z = problem.space.unflatten(z_flat)
    out = {}
    for s in SPLITS:
        interrupt.check()  # a long final evaluation stays interruptible
        out[s] = problem.objectives[s].evaluate(z)
    return out


def scenario_frame(problem, before: dict, after: dict) -> pd.DataFrame:
    """One row per member of every split: its axes, ACAI and start/tuned cost and metrics."""
    rows = []
    for split in SPLITS:
        _, cost0, m0 = before[split]
        _, cost1, m1 = after[split]
        for i, label in enumerate(problem.ensembles[split].labels):
            index, ok = fault_set_acai(label["faults"], problem.vehicle)
            row = dict(label, acai_no_yaw=index, survivable=ok)
            for tag, cost, m in (("start", cost0, m0), ("tuned", cost1, m1)):
                row[f"cost_{tag}"] = float(cost[i])
                row[f"crashed_{tag}"] = bool(m.crashed[i])
                row[f"tracking_deg2s_{tag}"] = float(m.tracking_cost_deg2s[i, POST])
                recovery = float(m.recovery_time_s[i, POST])  # after the first fault; inf: never
                row[f"recovery_s_{tag}"] = recovery if math.isfinite(recovery) else math.nan
                for name in FLIGHT_METRICS:
                    row[f"{name}_{tag}"] = float(getattr(m, name)[i, 0])
                for axis in ("roll", "pitch"):
                    row[f"{axis}_rms_deg_{tag}"] = float(getattr(m, f"{axis}_rms_deg")[i, POST])
                    row[f"{axis}_max_deg_{tag}"] = float(getattr(m, f"{axis}_max_abs_deg")[i, POST])
            rows.append(row)
    return pd.DataFrame(rows)


def fly(problem, z_flat, scenario, key):
    """One recorded flight (every 2nd step) of ``scenario`` with the gains of z — the
    controller's and the sensor gains, as the objective flies them."""
    z = problem.space.unflatten(z_flat)
    controller = problem.objectives["test"].controller_for(z)
    scenario = problem.space.with_sensors(z, scenario)
    return simulate(problem.vehicle, controller, scenario, key, decimation=2)


FLIGHT_METRICS = ("motor_activity", "control_effort", "saturated_fraction", "estimate_error_deg")


def step_response(problem, z_flat) -> dict:
    """Handling qualities of the fault-free loop (hexajax.handling, per axis) with the train
    split's sensors (its first member's preset, without noise: hexajax.handling.quiet): the
    test ensemble's first member flying the handling steps, so that the flight reuses the
    compiled recorder of ``before_after``."""
    test, train = problem.ensembles["test"], problem.ensembles["train"]
    template = member(test.scenario, 0)
    flown = train if template.sensors is not None and train.scenario.sensors is not None else test
    sensors = None if template.sensors is None else member(flown.scenario.sensors, 0)
    scenario = handling.step_scenario(dataclasses.replace(template, sensors=sensors))
    rows = handling.measure(fly(problem, z_flat, scenario, train.keys[0]))
    label = str(flown.rows["sensors"].iloc[0]) if sensors is not None else "ideal"
    return handling.labelled(rows, label)


def held_out_case(frame: pd.DataFrame) -> int:
    """Index (within the test split) of the survivable test member where the start gains did
    worst: the most telling before/after comparison."""
    test = frame[frame["split"] == "test"].reset_index(drop=True)
    pool = test[test["survivable"]] if test["survivable"].any() else test
    return int(pool["cost_start"].idxmax())


SUMMARY_KEYS = {"train": "train_cost", "validation": "val_cost", "test": "test_cost"}


def split_costs(results):
    return {SUMMARY_KEYS[s]: float(results[s][0]) for s in SPLITS}


def certification_envelope(cfg):
    """What a tune's result is certified over: its own envelope, else the default envelope's
    airframe, fault and wind ranges with the training sensors (an ideal tune is judged on ideal
    sensing, not on noise it never claimed to handle)."""
    from tuning import envelope

    if cfg.envelope is not None:
        return cfg.envelope.envelope
    # The training split's sensors and onsets: the onsets fit the tune's flight by construction.
    onsets = cfg.splits["train"].onsets
    base = dataclasses.replace(
        envelope.DEFAULT,
        sensors=tuple(cfg.splits["train"].sensors),
        onset_s=(float(min(onsets)), float(max(onsets))),
        faults=envelope.default_faults(cfg.vehicle.n_rotors),
    )
    return base


def ideal_comparison(problem, z_tuned, members: int) -> dict | None:
    """The tuned gains against a reference on ideal sensing: ``members`` draws of the
    certification envelope with ideal sensors (no corners), flown by both as ``certify`` flies
    them; the median post-fault tracking [deg² s] of the controllable members, the crashes,
    and the reference's median over the tuned one (the paper's TDC: how much better than the
    paper the tune flies where sensing hides nothing). The reference is the paper's TDC with
    its gains for the vehicle, or for a px4 tune the starting (PX4) gains: the paper's law is
    no PX4 baseline. None if ``members`` is 0 or no draw is controllable; a median or ratio
    with nothing finite to stand on is None."""
    from hexajax.control import make
    from tuning import certify

    if members <= 0:
        return None
    cfg, space, test = problem.cfg, problem.space, problem.objectives["test"]
    env = dataclasses.replace(certification_envelope(cfg), sensors=("ideal",))
    z = space.unflatten(z_tuned)
    if cfg.kind.split("+")[0] == "px4":
        name, reference = "the starting gains", test.controller_for(problem.z0)
    else:
        name, reference = "the paper's TDC", make("tdc", vehicle=problem.vehicle)
    tables = {}
    for tag, controller, adjust in (
        ("tuned", test.controller_for(z), functools.partial(space.with_sensors, z)),
        ("reference", reference, None),
    ):
        interrupt.check()
        table = certify.certify(
            controller,
            problem.vehicle,
            env,
            n=members,
            seed=cfg.seed,
            flight=cfg.flight.shared(),
            adjust=adjust,
            corners=False,
            chunk=problem.objectives["train"].chunk,
        ).table
        tables[tag] = table[table["feasible"]]
    if not len(tables["tuned"]):
        return None
    tuned, ref = (_finite_median(tables[t]["tracking_deg2s"]) for t in ("tuned", "reference"))
    return dict(
        members=members,
        controllable=int(len(tables["tuned"])),
        reference=name,
        tuned_median_deg2s=tuned,
        reference_median_deg2s=ref,
        ratio=ref / tuned if tuned and ref is not None else None,
        tuned_crashes=int(tables["tuned"]["crashed"].sum()),
        reference_crashes=int(tables["reference"]["crashed"].sum()),
    )


def _finite_median(values: pd.Series) -> float | None:
    """The median of the finite values (a member that crashed before its fault flew no
    post-fault window: NaN), None if there are none."""
    finite = values[np.isfinite(values)]
    return float(finite.median()) if len(finite) else None


def verdict(summary: dict) -> dict:
    """The honest verdict on a tune: worse than the start on the test split, crashes the start
    did not have, a failed certification — each said plainly (``lines``), ``ok`` if none."""
    b, t = summary["baseline"]["test_cost"], summary["tuned"]["test_cost"]
    c, cert = summary["test_crashes"], summary["certificate"]
    lines = []
    if t > b:
        lines.append(
            f"WORSE than the start on the held-out test split: {b:.1f} -> {t:.1f} "
            f"deg^2 s; do not use these gains"
        )
    if c["new_crashes"]:
        lines.append(
            f"the tuned gains crash {c['new_crashes']} held-out member(s) the start gains flew"
        )
    if not cert["certified"]:
        lines.append(
            f"NOT certified over the envelope: {'; '.join(cert['reasons'])} (certificate/REPORT.md)"
        )
    lines += summary["handling"]["flags"]
    return {"ok": not lines, "lines": lines}


def _percent(x) -> str:
    return "not measured" if x is None else f"{x:.1f} %"


def handling_summary(steps: dict, min_ratio: float, max_overshoot: float = 0.0) -> dict:
    """Start and tuned handling per axis, and a line for each axis whose fault-free bandwidth
    the tune cut below ``min_ratio`` of the start's ([objective] min_bandwidth_ratio), or lost
    (the tuned loop no longer settles where the start's did), or whose tuned overshoot is over
    ``max_overshoot`` % ([objective] max_overshoot_pct; 0: not checked)."""
    flags = []
    for axis in handling.AXES:
        over = steps["tuned"][axis].get("overshoot_pct")
        if max_overshoot and over is not None and over > max_overshoot:
            flags.append(
                f"UNDERDAMPED {axis} loop: fault-free overshoot {over:.1f} % > "
                f"{max_overshoot:g} % allowed ([objective] max_overshoot_pct; the start's: "
                f"{_percent(steps['start'][axis].get('overshoot_pct'))})"
            )
        b, t = steps["start"][axis]["bandwidth_rad_s"], steps["tuned"][axis]["bandwidth_rad_s"]
        if b is None or not min_ratio:
            continue
        if t is None:
            crashed = steps["tuned"][axis]["final_deg"] is None
            what = "crashes in" if crashed else "no longer settles after"
            flags.append(
                f"the tuned {axis} loop {what} a fault-free 5° step (the start's settled, at "
                f"{b:.1f} rad/s bandwidth): check handling before flying"
            )
        elif t < min_ratio * b:
            flags.append(
                f"SOFTER {axis} loop: fault-free attitude bandwidth {b:.1f} -> {t:.1f} rad/s "
                f"(x{t / b:.2f} < {min_ratio} allowed, [objective] min_bandwidth_ratio); rise "
                f"time {steps['start'][axis]['rise_s']} -> {steps['tuned'][axis]['rise_s']} s"
            )
    return dict(
        start=steps["start"],
        tuned=steps["tuned"],
        min_bandwidth_ratio=min_ratio,
        max_overshoot_pct=max_overshoot,
        flags=flags,
        note=f"{handling.NOTE}, the training sensors {handling.QUIET}; hexajax/handling.py",
    )
