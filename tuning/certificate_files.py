"""A certificate's files (``tuning.certify`` computes it): members.csv, certificate.json,
REPORT.md, its figure, and the worst members as simulate configs written through the inverse of
the simulate reader (``hexajax.config_table``), so that each one flies again with
``hexajax simulate --config``."""

from __future__ import annotations

from typing import cast

import jax
import numpy as np
import pandas as pd

from hexajax import ensemble, tomlfile
from hexajax import handling as hq
from hexajax.control.loop import features_of
from hexajax.vehicle import VehicleParams
from tuning import envelope as env_mod
from tuning.certify import (
    CERTIFY_STREAM,
    CONFIDENCE,
    Certificate,
    Thresholds,
    crashes_by_class,
)


def member_config(
    row,
    flight: ensemble.Flight,
    vehicle: VehicleParams,
    controller,
    seed: int,
    stream: int = CERTIFY_STREAM,
    sensor_gains: dict | None = None,
):
    """The simulate config of member ``row``, made from the scenario certification flew (the
    same envelope.build, the tuned ``sensor_gains`` on its sensors, its noise key)."""
    from hexajax import gains_file
    from hexajax.config import SimulationConfig

    rows = pd.DataFrame([row])[list(ensemble.AXES)].reset_index(drop=True)
    ens = env_mod.build(flight, vehicle, rows, seed, stream, "case")
    scenario = ens.scenario
    if sensor_gains and scenario.sensors is not None:
        scenario = gains_file.with_sensor_gains(scenario, sensor_gains)
    member = jax.tree.map(lambda x: np.asarray(x)[0], scenario)
    return SimulationConfig(
        vehicle=vehicle,
        controller=controller,
        scenario=member,
        seed=seed,
        integrator="rk4",
        decimation=1,
        realisation=stream + int(row["seed"]),
    )


def _rotors(row) -> str:
    """The flown rotor thrust and motor lag scales of a member, where they are not 1."""
    thrust, lag = float(row["thrust_scale"]), float(row["motor_lag_scale"])
    return "" if thrust == lag == 1.0 else f", thrust x{thrust:.3f}, motor lag x{lag:.3f}"


def case_toml(
    row,
    flight: ensemble.Flight,
    vehicle: VehicleParams,
    controller,
    seed: int,
    stream: int = CERTIFY_STREAM,
    sensor_gains: dict | None = None,
    gains: str | None = None,
    px4_source: dict | None = None,
) -> str:
    """A ``hexajax simulate --config`` file that flies member ``row`` exactly as certification
    flew it, written through the inverse of the simulate reader (hexajax.config_table): the
    controller's gains, the manoeuvre, faults, wind, sensors (with the tuned ``sensor_gains``),
    flown mass and inertia and noise realisation. ``gains``: the gains file certified (its FDI
    and position gains are not in a [tdc] table: the header says to fly it); ``px4_source``:
    where a px4 controller's airframe and thrust model come from, as a [px4] table takes it
    ({"params": absolute file} or {"airframe": name}); without one, a px4 controller's own
    geometry is carried by the ``gains`` file alone (the header says to fly it)."""
    from hexajax import config_table

    cfg = member_config(row, flight, vehicle, controller, seed, stream, sensor_gains)
    header = "\n".join(
        [
            f"Member {int(row['member'])} of a certification: {row['faults']} at "
            f"{row['onset_s']:.3f} s, sensors {row['sensors']}, inertia "
            f"x{row['inertia_scale']:.3f}, mass x{row['mass_scale']:.3f}{_rotors(row)}; cost "
            f"{row['cost']:.1f} deg² s, "
            + (f"crashed ({row['crash_reason']})" if row["crashed"] else "no crash"),
            "Fly it: hexajax simulate --config THIS.toml"
            + (
                f" --gains {gains}"
                if gains
                else "  (the parameter file of its [px4] table)"
                if px4_source and "params" in px4_source
                else ""
            ),
            "The noise key is fold_in(PRNGKey(seed), realisation); [flown] is the vehicle "
            "flown, relative to the [vehicle] the controller assumes.",
        ]
    )
    return tomlfile.dumps(config_table.table(cfg, px4_source, carried=gains is not None), header)


WORST_CASES = 5  # worst members written as simulate configs


def figure(table: pd.DataFrame, title: str, rms_deg: float = Thresholds.rms_deg):
    """Left: the cost distribution of controllable members (sorted, log scale; the tail is what
    a mean hides). Right: each member's flown inertia against its cost. One colour per sensor
    preset in both panels; on the right a filled dot is a pass (no crash, post-fault roll and
    pitch RMS < ``rms_deg``), a hollow dot a flight that missed the RMS bound, × a crash."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    from hexajax.plotting import plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2))
    ok = table[table["feasible"]]
    for k, (preset, part) in enumerate(ok.groupby("sensors", sort=False)):
        color = f"C{k % 10}"
        costs = np.sort(part["cost"].to_numpy())
        share = np.arange(1, len(costs) + 1) / len(costs)
        left.plot(share, costs, color=color, label=f"{preset} ({len(costs)})")
        passed = part[part["passed"]]
        missed = part[~part["passed"] & ~part["crashed"]]
        crashed = part[part["crashed"]]
        for rows, style, what in (
            (passed, dict(s=10, marker="o", color=color), "passed"),
            (missed, dict(s=14, marker="o", facecolors="none", edgecolors=color), "RMS missed"),
            (crashed, dict(s=30, marker="x", color=color), "crashed"),
        ):
            if len(rows):
                right.scatter(
                    rows["inertia_scale"],
                    rows["cost"],
                    alpha=0.7,
                    label=f"{preset}: {what} ({len(rows)})",
                    **style,
                )
    plain = FuncFormatter(lambda v, _: f"{v:g}")
    for ax in (left, right):
        ax.set_yscale("log")
        ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))  # 1, 2, 5 per decade
        ax.yaxis.set_major_formatter(plain)
        ax.yaxis.set_minor_formatter(NullFormatter())  # unlabelled: no colliding labels
    left.set_xlabel("share of controllable members (sorted by cost)")
    left.set_ylabel("member cost [deg² s]")
    left.set_title("cost distribution")
    if left.get_legend_handles_labels()[1]:  # nothing controllable: no curve, no legend
        left.legend(title="sensors", fontsize=8)
    left.grid(True, which="both", alpha=0.3)
    right.set_xlabel("flown inertia / model inertia [-]")
    right.set_ylabel("member cost [deg² s]")
    right.set_title("cost against the inertia error")
    if right.get_legend_handles_labels()[0]:
        right.legend(fontsize=7)
    right.grid(True, which="both", alpha=0.3)
    fig.suptitle(
        f"{title}\npass = no crash and post-fault roll and pitch RMS < {rms_deg:g}° "
        "(the cost is not the pass criterion)"
    )
    fig.tight_layout()
    return fig


def _rate(x) -> str:
    return "—" if np.isnan(x) else f"{x:.1%}"


def _finite(value):
    """JSON-safe: NaN (no controllable member to take a rate of) becomes null."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def write(
    cert: Certificate,
    out,
    *,
    title: str,
    flight: ensemble.Flight,
    vehicle: VehicleParams,
    controller,
    seed: int,
    spec: str,
    env: env_mod.Envelope,
    sensor_gains: dict | None = None,
    gains: str | None = None,
    px4_source: dict | None = None,
    inputs: dict | None = None,
    handling: dict | None = None,
) -> dict:
    """REPORT.md, certificate.json, members.csv, by_class.csv, distribution.png and
    worst_cases/*.toml into ``out`` (an existing directory); ``sensor_gains``: the tuned sensor
    gains {field: value} the members flew (recorded, and flown by the worst-case files);
    ``gains``: the gains file certified, for the worst-case files' headers (None: the paper's);
    ``px4_source``: where a px4 controller's airframe came from (case_toml); ``inputs``:
    {file: SHA-256} of every file the certification read (what the certificate is about);
    ``handling``: the gains' fault-free step response per axis (hexajax.handling.fly) and the
    ``sensors`` preset it flew."""
    from pathlib import Path

    from hexajax import io, plotting

    out = Path(out)
    summary = cert.summary() | {
        "controller": spec,
        "envelope": env.as_table(),
        "seed": seed,
        "sensor_gains": dict(sensor_gains or {}),
        "inputs": dict(inputs or {}),
        "handling": handling,
    }
    table = cert.table
    io.write_table(table, out / "members.csv")
    by_class = crashes_by_class(table)
    io.write_table(by_class, out / "by_class.csv")
    plotting.save(figure(table, title, cert.thresholds.rms_deg), out / "distribution.png")
    # Crashes first: a crash ends the cost integral early, so cost alone ranks them too low.
    worst = (
        table[table["feasible"]].sort_values(["crashed", "cost"], ascending=False).head(WORST_CASES)
    )
    cases = []
    (out / "worst_cases").mkdir(exist_ok=True)

    def write_case(name, row, stream=CERTIFY_STREAM):
        """One writer for every worst case: each flies what was certified, nothing dropped."""
        io.write_text(
            case_toml(
                row,
                flight,
                vehicle,
                controller,
                seed,
                stream,
                sensor_gains=sensor_gains,
                gains=gains,
                px4_source=px4_source,
            ),
            out / name,
        )
        cases.append((name, row))

    for rank, (_, row) in enumerate(worst.iterrows(), 1):
        write_case(f"worst_cases/{rank}_member{int(row['member'])}.toml", row)
    adversarial_lines = []
    if cert.adversarial is not None:
        from tuning.adversary import ADVERSARY_STREAM, PARAMETERS

        a = cert.adversarial
        a_ok = a[a["feasible"]].sort_values(["crashed", "cost"], ascending=False)
        io.write_table(a, out / "adversarial.csv")
        for rank, (_, row) in enumerate(a_ok.head(WORST_CASES).iterrows(), 1):
            write_case(
                f"worst_cases/adversarial_{rank}_start{int(row['member'])}.toml",
                row,
                ADVERSARY_STREAM,
            )
        s_adv = cert.summary()["adversarial"]
        adversarial_lines = [
            "## Adversarial search",
            "",
            f"Projected gradient ascent of {s_adv['starts']} starts (envelope draws) on "
            f"{', '.join(PARAMETERS)} within the envelope (tuning/adversary.py): "
            f"{s_adv['crashes']} crash(es) in {s_adv['controllable_starts']} controllable cases "
            f"({s_adv['crashes_at_start']} of them at the start point); the median start's cost "
            f"rose ×{s_adv['median_cost_gain']:.2f}, the worst reached {s_adv['worst_cost']:.1f} "
            "deg² s. `adversarial.csv` holds every start's worst point.",
            "",
        ]
    summary["worst_cases"] = [name for name, _ in cases]
    io.write_json(_finite(summary), out / "certificate.json")
    s = summary
    lines = [
        f"# Certification: {title}",
        "",
        f"**{cert.line()}**",
        "",
        f"Thresholds: pass rate ≥ {cert.thresholds.pass_rate:.0%} of the controllable members, "
        f"at most {cert.thresholds.max_crashes} crash(es) among them, a pass = no crash and "
        f"post-fault roll and pitch RMS < {cert.thresholds.rms_deg:g}°"
        + (
            f"; false isolations per flight ≤ {cert.thresholds.false_alarms:g}"
            if features_of(controller).fdi
            else ""
        )
        + ".",
        "",
        "| | |",
        "|---|---|",
        f"| members | {s['members']} ({s['drawn']} drawn + {s['corners']} corners) |",
        f"| controllable (ACAI with yaw given up > 0) | {s['controllable_members']} |",
        f"| pass rate (controllable) | {s['pass_rate']:.1%} |",
        f"| pass rate of the draws (≥ at {CONFIDENCE:.0%} confidence) / of the corners | "
        f"{_rate(s['pass_rate_draws'])} (≥ {_rate(s['pass_rate_draws_lower'])}) / "
        f"{_rate(s['pass_rate_corners'])} |",
        f"| crashes (controllable / infeasible) | {s['crashes']} / {s['infeasible_crashes']} |",
        f"| median / CVaR10 / worst cost [deg² s] | {s['median_cost']:.1f} / "
        f"{s['cvar10_cost']:.1f} / {s['worst_cost']:.1f} |",
        f"| FDI false isolations per flight | {s['false_alarms_per_flight']:.3f} |",
        "",
        "The envelope (members drawn by a decorrelated scrambled Sobol sequence"
        + (
            ", plus every fault set × sensor preset × inertia bound × mass bound in the "
            "strongest wind):"
            if s["corners"]
            else "; its corners were not flown, `[envelope] corners = false`):"
        ),
        "",
        "| axis | range |",
        "|---|---|",
        *[f"| {k} | {v} |" for k, v in env.as_table().items() if k != "faults"],
        f"| faults | {', '.join(env.faults)} |",
        "",
        "## By fault class, sensors and inertia",
        "",
        "| fault class | sensors | inertia | members | passed | crashes | infeasible | false "
        "isolations | median cost |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|",
        *[
            f"| {r.fault_class} | {r.sensors} | {r.inertia} | {r.members} | {r.passed} | "
            f"{r.crashes} | {r.infeasible} | {r.false_isolations} | {r.median_cost:.1f} |"
            for r in by_class.itertuples()
        ],
        "",
        "![cost distribution](distribution.png)",
        "",
        *_handling_lines(handling),
        *_member_overshoot_lines(cast("dict | None", summary["overshoot_pct"])),
        *adversarial_lines,
        "## Worst controllable members",
        "",
        "Each is a `hexajax simulate` config that flies the member exactly as certified "
        "(same noise realisation, flown inertia and mass):",
        "",
        "| file | faults | sensors | inertia | mass | cost | outcome |",
        "|---|---|---|---:|---:|---:|---|",
        *[
            f"| `{name}` | {r['faults']} | {r['sensors']} | {r['inertia_scale']:.3f} | "
            f"{r['mass_scale']:.3f} | {r['cost']:.1f} | "
            f"{'crashed (' + r['crash_reason'] + ')' if r['crashed'] else 'flown'} |"
            for name, r in cases
        ],
    ]
    io.write_text("\n".join(lines) + "\n", out / "REPORT.md")
    return _finite(summary)


def _member_overshoot_lines(overshoot: dict | None) -> list[str]:
    if not overshoot:
        return []
    r, p = overshoot["roll"], overshoot["pitch"]
    return [
        "On the envelope's members, before their faults (the manoeuvre's +5° steps in the "
        "member's wind and sensing; tuning/objective.py, overshoot_pct): overshoot median "
        f"{r['median']:.1f} % roll / {p['median']:.1f} % pitch, 95th percentile "
        f"{r['p95']:.1f} % / {p['p95']:.1f} %.",
        "",
    ]


def _handling_lines(handling: dict | None) -> list[str]:
    if not handling:
        return []
    return [
        "## Handling qualities",
        "",
        f"The gains' fault-free loop ({hq.NOTE}, {handling['sensors']} sensing {hq.QUIET}; "
        "hexajax/handling.py; against the final value; — : not settled):",
        "",
        *hq.table({"certified": handling}),
        "",
    ]
