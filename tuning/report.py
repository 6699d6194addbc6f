"""The files of a tuning run: gains.json, history.csv, scenarios.csv, summary.json, figures and
REPORT.md, of the evaluation in tuning/evaluation.py."""

from __future__ import annotations

import dataclasses
import functools
import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from hexajax import handling, interrupt, io, plotting, tunable
from hexajax.config import vehicle_table
from hexajax.control.loop import features_of
from hexajax.gains_file import form_of, gains_table
from hexajax.metrics import RAD2DEG
from hexajax.rollout import member
from tuning import params
from tuning.ensemble import SPLITS
from tuning.evaluation import (
    FLIGHT_METRICS,
    SUMMARY_KEYS,
    certification_envelope,
    evaluate,
    fly,
    handling_summary,
    held_out_case,
    ideal_comparison,
    scenario_frame,
    split_costs,
    step_response,
    verdict,
)

plt = plotting.plt


def flight_figures(frame: pd.DataFrame) -> dict:
    """Test-split means, start vs tuned: tracking cost [deg² s] and the flight metrics."""
    test = frame[frame["split"] == "test"]
    out = {}
    for tag in ("start", "tuned"):
        out[tag] = {"tracking_cost_deg2s": float(test[f"tracking_deg2s_{tag}"].mean())}
        out[tag] |= {name: float(test[f"{name}_{tag}"].mean()) for name in FLIGHT_METRICS}
    return out


def cost_curves(history: pd.DataFrame, method: str):
    with plt.rc_context(plotting.STYLE):
        fig, ax = plt.subplots(figsize=(5.0, 3.2))
        h = history[history["step"] > 0]
        ax.plot(h["rollouts"], h["train_cost"], label="train", color="C0")
        v = history.dropna(subset=["val_cost"])
        ax.plot(v["rollouts"], v["val_cost"], "o-", label="validation", color="C1", markersize=3)
        ax.set_yscale("log")
        ax.set_xlabel("rollouts of the training ensemble")
        ax.set_ylabel("cost [deg² s]")
        ax.set_title(f"tuning cost ({method})")
        ax.legend()
        fig.tight_layout()
    return fig


def before_after(problem, z_start, z_tuned, index: int):
    """Roll and pitch time histories of one test member, start vs tuned gains."""
    ens = problem.ensembles["test"]
    scenario, key = member(ens.scenario, index), ens.keys[index]
    trajs = {
        tag: fly(problem, z, scenario, key) for tag, z in (("start", z_start), ("tuned", z_tuned))
    }
    label = ens.labels[index]
    onsets = plotting.fault_onsets(scenario.faults, scenario.duration)
    with plt.rc_context(plotting.STYLE):
        fig, axes = plt.subplots(2, 1, figsize=(6.0, 4.2), sharex=True)
        for k, (name, col) in enumerate((("roll", 1), ("pitch", 2))):
            ax = axes[k]
            t = np.asarray(trajs["start"].t)
            ax.plot(
                t,
                np.asarray(trajs["start"].command)[:, col] * RAD2DEG,
                "k--",
                lw=0.8,
                label="command",
            )
            for tag, color in (("start", "C3"), ("tuned", "C0")):
                tr = trajs[tag]
                ax.plot(
                    np.asarray(tr.t),
                    np.asarray(tr.euler)[:, k] * RAD2DEG,
                    color=color,
                    label=f"{tag} gains",
                )
            ax.set_ylabel(f"{name} [deg]")
            plotting._mark(ax, onsets)
        axes[0].legend(ncol=3)
        axes[0].set_title(
            f"held-out test case: {label['faults']}, onset {label['onset_s']:g} s, "
            f"W20 = {label['turbulence_w20']:.1f} m/s"
        )
        axes[-1].set_xlabel("time [s]")
        fig.tight_layout()
    return fig


def per_scenario(frame: pd.DataFrame):
    """Mean test cost per fault set, start vs tuned (log scale)."""
    test = frame[frame["split"] == "test"]
    g = test.groupby("faults", sort=False)[["cost_start", "cost_tuned"]].mean()
    with plt.rc_context(plotting.STYLE):
        fig, ax = plt.subplots(figsize=(6.0, 3.2))
        x = np.arange(len(g))
        ax.bar(x - 0.2, g["cost_start"], 0.4, label="start gains", color="C3")
        ax.bar(x + 0.2, g["cost_tuned"], 0.4, label="tuned gains", color="C0")
        ax.set_xticks(x, g.index, rotation=20, ha="right")
        ax.set_yscale("log")
        ax.set_ylabel("mean test cost [deg² s]")
        ax.set_title("held-out test faults (mean over onsets and wind)")
        ax.legend()
        fig.tight_layout()
    return fig


def write_outputs(out: Path, problem, state: dict, meta: dict) -> dict:
    """Evaluate start and tuned gains and write every output file; returns the summary."""
    out = Path(out)
    cfg, space = problem.cfg, problem.space
    z_start = np.asarray(space.flatten(problem.z0))
    z_tuned = np.asarray(state["selected_z"])
    sizes = "/".join(str(problem.objectives[s].ensemble.size) for s in SPLITS)
    print(
        f"hexajax tune: evaluating the starting and tuned gains on every split ({sizes} "
        "members)...",
        file=sys.stderr,
        flush=True,
    )
    before, after = evaluate(problem, z_start), evaluate(problem, z_tuned)
    interrupt.check()  # a Ctrl-C during the evaluation stops here, not after the certificate
    tuned = space.to_gains(space.unflatten(z_tuned), cfg.start)
    tuned_sensors = space.sensor_values(space.unflatten(z_tuned))
    history = pd.DataFrame(meta["history"])
    frame = scenario_frame(problem, before, after)
    io.write_table(history, out / "history.csv")
    io.write_table(frame, out / "scenarios.csv")
    io.write_json(
        gains_document(cfg, meta["method"], tuned, tuned_sensors, problem.vehicle, space.names),
        out / "gains.json",
    )
    plotting.save(cost_curves(history, meta["method"]), out / "cost_curves.png")
    case = held_out_case(frame)
    plotting.save(before_after(problem, z_start, z_tuned, case), out / "held_out_case.png")
    plotting.save(per_scenario(frame), out / "per_scenario.png")
    test = frame[frame["split"] == "test"]
    steps = {tag: step_response(problem, z) for tag, z in (("start", z_start), ("tuned", z_tuned))}
    flights = flight_figures(frame)
    summary = dict(
        baseline=split_costs(before),
        tuned=split_costs(after),
        method=meta["method"],
        test_flights=flights,
        preset=cfg.preset,
        iterations=int(meta["step"]),
        rollouts=int(meta["rollouts"]),
        wall_s=round(float(meta["wall_s"]), 2),
        members={s: problem.ensembles[s].size for s in SPLITS},
        test_crashes=dict(
            start=int(test["crashed_start"].sum()),
            tuned=int(test["crashed_tuned"].sum()),
            tuned_survivable=int((test["crashed_tuned"] & test["survivable"]).sum()),
            new_crashes=int(
                (test["crashed_tuned"] & ~test["crashed_start"] & test["survivable"]).sum()
            ),
            infeasible_members=int((~test["survivable"]).sum()),
        ),
    )
    summary["tuning_ranges"] = {name: space.range_text(name) for name in space.names}
    summary["at_edge"] = space.at_edges(space.unflatten(z_tuned))  # {name: lower | upper}
    if "adversarial" in meta:  # min–max rounds (tuning/minmax.py): what each one found
        summary["adversarial_rounds"] = meta["adversarial"]["rounds"]
    if "detector" in meta:  # the +fdi detector stage (tuning/detector.py)
        summary["detector"] = {k: v for k, v in meta["detector"].items() if k != "z"}
    interrupt.check()
    certificate = certify_result(problem, z_tuned, out / "certificate", steps["tuned"])
    interrupt.check()
    summary["certificate"] = certificate
    summary["ideal_sensing"] = ideal_sensing(problem, z_tuned)
    interrupt.check()
    summary["handling"] = handling_summary(
        steps, cfg.min_bandwidth_ratio, cfg.weights.max_overshoot_pct
    )
    summary["verdict"] = verdict(summary)
    document = gains_document(
        cfg, meta["method"], tuned, tuned_sensors, problem.vehicle, space.names
    )
    document["certificate"] = {k: certificate[k] for k in CERTIFICATE_KEYS}
    document["handling"] = summary["handling"]
    document["verdict"] = summary["verdict"]
    document["at_edge"] = summary["at_edge"]
    document["ideal_sensing"] = summary["ideal_sensing"]
    io.write_json(document, out / "gains.json")  # again, with its certificate
    io.write_text(_report(summary, cfg, frame, tuned, case, tuned_sensors), out / "REPORT.md")
    io.write_json(summary, out / "summary.json")  # last: its presence marks a finished run
    return summary


CERTIFICATE_KEYS = (
    "certified",
    "reasons",
    "members",
    "controllable_members",
    "pass_rate",
    "pass_rate_draws",
    "pass_rate_draws_lower",
    "pass_rate_corners",
    "crashes",
    "cvar10_cost",
    "worst_cost",
    "false_alarms_per_flight",
    "overshoot_pct",
    "envelope",
    "thresholds",
)


def certify_result(problem, z_tuned, out: Path, handling: dict | None = None) -> dict:
    """Certify the tuned gains over ``certification_envelope`` (tuning/certify.py) and write the
    certificate's files into ``out``; its summary."""
    from tuning import certificate_files, certify

    cfg = problem.cfg
    z = problem.space.unflatten(z_tuned)
    controller = problem.objectives["test"].controller_for(z)
    env = certification_envelope(cfg)
    # A tune without an [envelope] is certified with the corners of the default envelope.
    corners = cfg.envelope is None or cfg.envelope.with_corners("certify")
    print(
        f"hexajax tune: certifying the tuned gains over the envelope "
        f"({cfg.certify_members} members{' + corners' if corners else ', no corners'})...",
        file=sys.stderr,
        flush=True,
    )
    flight = cfg.flight.shared()
    fdi = features_of(controller).fdi
    cert = certify.certify(
        controller,
        problem.vehicle,
        env,
        n=cfg.certify_members,
        seed=cfg.seed,
        flight=flight,
        fdi=fdi,
        adjust=functools.partial(problem.space.with_sensors, z),
        corners=corners,
        chunk=problem.objectives["train"].chunk,
    )
    out.mkdir(parents=True, exist_ok=True)
    return certificate_files.write(
        cert,
        out,
        title=f"tuned {cfg.kind} gains",
        flight=flight,
        vehicle=problem.vehicle,
        controller=controller,
        seed=cfg.seed,
        spec=cfg.kind,
        env=env,
        sensor_gains=_fields(problem.space.sensor_values(z)),
        gains=str((out.parent / "gains.json").resolve()),
        px4_source=px4_source(cfg),
        handling=handling,
    )


def ideal_sensing(problem, z_tuned) -> dict | None:
    """``evaluation.ideal_comparison`` of the tuned gains on the config's ``ideal_members``
    draws."""
    n = problem.cfg.ideal_members
    if n:
        print(
            f"hexajax tune: flying {n} ideal-sensing envelope draws with the tuned gains and "
            "the reference...",
            file=sys.stderr,
            flush=True,
        )
    return ideal_comparison(problem, z_tuned, n)


def ideal_lines(ideal: dict | None) -> list[str]:
    """REPORT.md's paragraph on the ideal-sensing comparison (``ideal_sensing``)."""
    if ideal is None:
        return []
    return [
        f"Ideal sensing ({ideal['members']} draws of the certification envelope with ideal "
        f"sensors, {ideal['controllable']} controllable; `ideal_members`): median "
        f"post-fault tracking {_num(ideal['tuned_median_deg2s'])} deg² s with the tuned gains "
        f"against {_num(ideal['reference_median_deg2s'])} with {ideal['reference']}: "
        f"**×{_num2(ideal['ratio'])}**; crashes {ideal['tuned_crashes']} tuned, "
        f"{ideal['reference_crashes']} reference.",
        "",
    ]


def px4_source(cfg) -> dict | None:
    """Where a px4 tune's airframe came from, as its worst-case files' [px4] table takes it."""
    if cfg.kind.split("+")[0] != "px4":
        return None
    t = cfg.raw.get("px4") or {}
    if "params" in t:
        return {"params": str(Path(t["params"]).resolve())}
    return {"airframe": t["airframe"]} if "airframe" in t else None


def gains_document(cfg, method: str, tuned, tuned_sensors: dict, vehicle, free=None) -> dict:
    """What gains.json holds: the controller's tuned and starting gains with units, the tuned
    sensor gains (if any were free) and the vehicle tuned for; ``free``: the gains searched
    (default the config's; a detector stage adds outer.fdi.*)."""
    return dict(
        controller=form_of(cfg.controller),
        spec=cfg.kind,
        method=method,
        preset=cfg.preset,
        free=list(cfg.free if free is None else free),
        tuned=gains_table(tuned),
        start=gains_table(cfg.start),
        note=f"every declared gain of the {cfg.kind} controller (roll/pitch or one value); "
        "free ones tuned, the rest as flown",
        vehicle=vehicle_table(vehicle),
        **_px4_block(cfg.controller),
        **(
            {
                "sensors": dict(
                    tuned=_fields(tuned_sensors),
                    start=_fields(cfg.sensor_start),
                    note="onboard sensor processing (hexajax/sensors.py): fly it "
                    "with a [sensors] table",
                )
            }
            if tuned_sensors
            else {}
        ),
    )


def _px4_block(controller) -> dict:
    """A px4 controller's own rotor geometry and THR_MDL_FAC (what ``hexajax export`` writes)."""
    if controller.kind != "px4":
        return {}
    from hexajax.px4.params import airframe_table

    return {"px4": airframe_table(controller)}


def _fields(sensor_gains: dict) -> dict:
    """{Sensors field: value} of {sensors.FIELD: value}: what a [sensors] table takes."""
    return {name.split(".", 1)[1]: value for name, value in sensor_gains.items()}


def _fmt_gain(g, name):
    v = np.atleast_1d(np.asarray(tunable.get(g, params.gain_path(name)), dtype=float))
    return " / ".join(f"{x:.4g}" for x in v)


def _share(x) -> str:
    return "—" if x is None else f"{x:.1%}"


def _num(x) -> str:
    return "—" if x is None else f"{x:.1f}"


def _num2(x) -> str:
    return "—" if x is None else f"{x:.2f}"


def _risk_words(w) -> str:
    if w.risk == "mean":
        return "mean"
    if w.risk == "excess":
        return f"mean excess over the cost of {w.bar_deg:g}° RMS"
    tail = f"CVaR at α = {w.alpha:g} (mean of the worst {w.alpha:.0%})"
    return tail if w.risk == "cvar" else f"{w.blend:g} × mean + {1 - w.blend:g} × {tail}"


def _rounds_lines(rounds, cfg) -> list[str]:
    """REPORT.md's sentence on the min–max rounds, if the tune had any."""
    if not rounds:
        return []
    found = "; ".join(
        f"step {r['step']}: {r['crashes']} crash(es), worst {r['worst_cost']:.1f}" for r in rounds
    )
    return [
        f"Min–max rounds (`[adversarial]`, tuning/minmax.py): {len(rounds)} searches of "
        f"{cfg.adversarial.starts} starts put their {cfg.adversarial.members} worst cases "
        f"into the training split ({found} deg² s).",
        "",
    ]


def _detector_lines(stage, cfg) -> list[str]:
    """REPORT.md's table of the detector stage (tuning/detector.py), if the tune had one."""
    if not stage:
        return []
    start = tunable.get(cfg.start, "outer.fdi")
    kept = (
        "the searched gains"
        if stage["kept"] == "searched"
        else "the start gains (the best did not beat them on the selection draws)"
    )
    lines = [
        "Detector stage (`[detector]`, tuning/detector.py): CMA-ES over "
        + ", ".join(f"`outer.fdi.{n}`" for n in stage["gains"])
        + " with the tuned attitude gains, the training split flown "
        f"{stage['train_evaluations']} times, {stage['wall_s']:.0f} s, judged against the "
        f"start on {stage['selection']} selection members (tuning/detector.py); kept {kept}: "
        + ", ".join(f"{n} {getattr(start, n):.4g} → {v:.4g}" for n, v in stage["gains"].items())
        + ".",
        "",
        "| detector | split | false isolations / flight | dead rotors missed | mean delay [s] | "
        "crashed | score |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for tag in ("start", "searched"):
        for split in ("train", "selection"):
            r = stage[tag][split]
            lines.append(
                f"| {tag} | {split} | {r['false_per_flight']:.3f} | {_share(r['missed_share'])} | "
                f"{r['delay_s']:.2f} | {_share(r['crash_share'])} | {r['score']:.3g} |"
            )
    return lines + [""]


def _report(summary, cfg, frame, tuned, case, tuned_sensors) -> str:
    b, t = summary["baseline"], summary["tuned"]
    v, cert = summary["verdict"], summary["certificate"]
    verdict_lines = (
        [f"**Verdict: {line}.**" for line in v["lines"]]
        if not v["ok"]
        else [
            "**Verdict: better than the start on the held-out test split, no new "
            "crashes, and certified over the envelope.**"
        ]
    )
    lines = [
        f"# Tuning report — preset `{cfg.preset}`, method `{summary['method']}`",
        "",
        *verdict_lines,
        "",
        f"Certification (`certificate/REPORT.md`): {_share(cert['pass_rate'])} of "
        f"{cert['controllable_members']} controllable envelope members pass, {cert['crashes']} "
        f"crash; CVaR10 cost {_num(cert['cvar10_cost'])} deg² s, worst "
        f"{_num(cert['worst_cost'])}.",
        "",
        *ideal_lines(summary.get("ideal_sensing")),
        f"{summary['iterations']} steps, {summary['rollouts']} training rollouts, "
        f"{summary['wall_s']:.1f} s of search (compile included). Members: "
        + ", ".join(f"{k} {v}" for k, v in summary["members"].items())
        + ". Cost per member: post-fault ∫(e_φ² + e_θ²) dt [deg² s] plus the weighted terms of "
        f"`tuning/objective.py` (weights {dataclasses.asdict(cfg.weights)}); a split's cost is "
        f"the members' {_risk_words(cfg.weights)}.",
        "",
        *_rounds_lines(summary.get("adversarial_rounds"), cfg),
        *_detector_lines(summary.get("detector"), cfg),
        "| split | start gains | tuned gains | tuned / start |",
        "|---|---:|---:|---:|",
    ]
    for s in SPLITS:
        k = SUMMARY_KEYS[s]
        ratio = t[k] / b[k] if b[k] > 0 else math.nan
        lines.append(f"| {s} | {b[k]:.2f} | {t[k]:.2f} | {ratio:.3f} |")
    lines += [
        "",
        f"Free gains of the `{cfg.kind}` controller (roll / pitch where two):",
        "",
        "| gain | start | tuned | tuning range |",
        "|---|---:|---:|---:|",
    ]
    edges = summary["at_edge"]
    for name in cfg.free:
        if params.is_sensor(name):
            start, end = f"{cfg.sensor_start[name]:.4g}", f"{tuned_sensors[name]:.4g}"
        else:
            start, end = _fmt_gain(cfg.start, name), _fmt_gain(tuned, name)
        mark = f" (at its {edges[name]} bound)" if name in edges else ""
        lines.append(f"| {name} | {start} | {end}{mark} | {summary['tuning_ranges'][name]} |")
    if edges:
        lines += ["", edge_note(summary)]
    f = summary["test_flights"]
    lines += [
        "",
        "Test split, mean per member:",
        "",
        "| gains | tracking cost [deg² s] | motor activity | effort | at a limit | "
        "estimate error [deg] |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for tag in ("start", "tuned"):
        m = f[tag]
        lines.append(
            f"| {tag} | {m['tracking_cost_deg2s']:.2f} | {m['motor_activity']:.4f} | "
            f"{m['control_effort']:.3f} | {m['saturated_fraction']:.3f} | "
            f"{m['estimate_error_deg']:.2f} |"
        )
    lines += ["", *handling_table(summary["handling"])]
    sensors = sorted({s for s in frame["sensors"]}) if "sensors" in frame else ["ideal"]
    lines += [
        "",
        f"Sensor presets flown: {', '.join(sensors)} (train: "
        f"{', '.join(cfg.splits['train'].sensors)}; test: "
        f"{', '.join(cfg.splits['test'].sensors)}). Motor activity: RMS over steps and "
        "rotors of the step-to-step rotor command change / Ω_max.",
    ]
    c = summary["test_crashes"]
    lines += [
        "",
        f"Test crashes: start gains {c['start']}, tuned gains {c['tuned']} "
        f"({c['tuned_survivable']} of them in physically survivable cases; "
        f"{c['infeasible_members']} test members are infeasible by ACAI with yaw given up).",
        "",
        "![cost curves](cost_curves.png)",
        "",
        "![held-out case](held_out_case.png)",
        "",
        "![per scenario](per_scenario.png)",
        "",
        "Per-member costs and metrics: `scenarios.csv`; history: `history.csv`.",
        "",
    ]
    return "\n".join(lines)


def edge_note(summary: dict) -> str:
    """One line on the gains tuned to a bound of their range (summary's "at_edge")."""
    ranges = summary["tuning_ranges"]
    named = ", ".join(f"{n} ({b} bound of {ranges[n]})" for n, b in summary["at_edge"].items())
    return (
        f"At a bound of the tuning range: {named}. The search pressed against the bound, and "
        "the best gains may lie beyond it (each range is the gain's declaration: `hexajax tune "
        "--list-gains`)."
    )


def handling_table(h: dict) -> list[str]:
    """REPORT.md lines: rise time, overshoot, settling and bandwidth, start and tuned, per axis."""
    return [
        f"Handling qualities ({h['note']}; against the final value; — : not settled):",
        "",
        *handling.table({tag: h[tag] for tag in ("start", "tuned")}),
        "",
        "Bounds ([objective]): tuned bandwidth at least "
        + (f"{h['min_bandwidth_ratio']:g} × the start's" if h["min_bandwidth_ratio"] else "(off)")
        + ", tuned overshoot at most "
        + (f"{h['max_overshoot_pct']:g} %" if h.get("max_overshoot_pct") else "(off)")
        + ".",
    ]
