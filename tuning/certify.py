"""Certification of gains over an uncertainty envelope (``tuning.envelope``): thousands of
members drawn from it plus its corners, flown with the gains, judged member by member.

A member **passes** when it does not crash and its post-fault roll and pitch RMS errors are
both below ``rms_deg`` (5°, the sweeps' success threshold). A crash counts against the gains
only when the fully developed faults leave hover controllable (ACAI with yaw given up > 0,
``hexajax.analysis``); an infeasible member is reported but not held against them. The gains
are **certified** when, over the controllable members, the pass rate is at least
``pass_rate``, there are at most ``max_crashes`` crashes and (controllers with ``+fdi``) the
false isolations per flight stay below ``false_alarms``.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pandas as pd

from hexajax import ensemble, tomlfile
from hexajax import handling as hq
from hexajax.analysis import fault_set_acai
from hexajax.control.loop import features_of
from hexajax.fault_sets import FaultSet
from hexajax.metrics import CRASH_REASONS
from hexajax.vehicle import VehicleParams
from tuning import envelope as env_mod
from tuning.objective import POST, CostWeights, evaluate_members

CHUNK = 256  # members per compiled call: every certification of a controller shares one compile
CERTIFY_STREAM = 7_000_003  # noise keys never shared with a tuning split
DEFAULT_WEIGHTS = CostWeights()
TAIL = 0.1  # CVaR level reported: the mean cost of the worst 10 % of members


@dataclasses.dataclass(frozen=True)
class Thresholds:
    pass_rate: float = 0.95  # share of controllable members that must pass
    max_crashes: int = 0  # crashes among controllable members
    rms_deg: float = 5.0  # post-fault roll and pitch RMS of a pass [deg]
    false_alarms: float = 0.01  # healthy rotors isolated per flight (+fdi controllers)


@dataclasses.dataclass(frozen=True)
class Certificate:
    """The verdict and the table behind it (one row per member)."""

    certified: bool
    reasons: tuple[str, ...]  # why not (empty when certified)
    table: pd.DataFrame
    thresholds: Thresholds
    adversarial: pd.DataFrame | None = None  # tuning.adversary.search rows, with feasible

    def summary(self) -> dict:
        t = self.table
        ok = t[t["feasible"]]
        costs = np.sort(ok["cost"].to_numpy())
        tail = costs[-max(1, int(np.ceil(TAIL * len(costs)))) :] if len(costs) else costs
        return {
            "certified": self.certified,
            "reasons": list(self.reasons),
            "members": int(len(t)),
            "drawn": int((t["kind"] == "draw").sum()),
            "corners": int((t["kind"] == "corner").sum()),
            "controllable_members": int(len(ok)),
            "pass_rate": float(ok["passed"].mean()) if len(ok) else float("nan"),
            "crashes": int(ok["crashed"].sum()),
            "infeasible_crashes": int(t[~t["feasible"]]["crashed"].sum()),
            "median_cost": float(np.median(costs)) if len(costs) else float("nan"),
            "cvar10_cost": float(np.mean(tail)) if len(tail) else float("nan"),
            "worst_cost": float(costs[-1]) if len(costs) else float("nan"),
            "false_alarms_per_flight": float(t["fdi_false_alarms"].mean()),
            "thresholds": dataclasses.asdict(self.thresholds),
        } | self._adversarial_summary()

    def _adversarial_summary(self) -> dict:
        a = self.adversarial
        if a is None:
            return {"adversarial": None}
        ok = a[a["feasible"]]
        return {
            "adversarial": {
                "starts": int(len(a)),
                "controllable_starts": int(len(ok)),
                "crashes": int(ok["crashed"].sum()),
                "crashes_at_start": int(ok["start_crashed"].sum()),
                "worst_cost": float(ok["cost"].max()) if len(ok) else float("nan"),
                "median_cost_gain": float(np.median(ok["cost"] / ok["start_cost"]))
                if len(ok)
                else float("nan"),
            }
        }

    def line(self) -> str:
        s = self.summary()
        if not s["controllable_members"]:
            return f"NOT certified: {'; '.join(self.reasons)}"
        verdict = "CERTIFIED" if self.certified else "NOT certified"
        return (
            f"{verdict}: {s['pass_rate']:.1%} of {s['controllable_members']} controllable "
            f"members pass, {s['crashes']} crash; CVaR10 cost {s['cvar10_cost']:.1f} deg² s"
            + ("" if self.certified else f" ({'; '.join(self.reasons)})")
        )


def members(env: env_mod.Envelope, n: int, seed: int, corners: bool = True) -> pd.DataFrame:
    """``n`` envelope draws plus (``corners``) its corners."""
    parts = [env_mod.draw(env, n, seed, CERTIFY_STREAM)]
    parts += [env_mod.corners(env)] if corners else []
    rows = pd.concat(parts, ignore_index=True)
    rows["seed"] = np.arange(len(rows))  # the noise realisation of each member
    rows.insert(0, "kind", ["draw"] * n + ["corner"] * (len(rows) - n))
    rows.insert(0, "member", np.arange(len(rows)))
    return rows


def annotate(rows: pd.DataFrame, vehicle: VehicleParams) -> pd.DataFrame:
    """Add each member's fault class and whether hover stays controllable (ACAI of the fully
    developed faults, yaw given up, at the member's mass to 0.1 %)."""
    rows = rows.copy()
    n = vehicle.n_rotors
    cache = {}

    def feasible(spec, mass):
        key = (spec, round(float(mass), 3))
        if key not in cache:
            flown = dataclasses.replace(vehicle, mass=vehicle.mass * key[1])
            cache[key] = fault_set_acai(spec, flown)[1]
        return cache[key]

    rows["fault_class"] = [FaultSet.parse(f, n).fault_class for f in rows["faults"]]
    rows["feasible"] = [feasible(f, m) for f, m in zip(rows["faults"], rows["mass_scale"])]
    return rows


def chunk_size() -> int:
    """Members per compiled call: CHUNK, rounded up to split evenly over the devices."""
    from hexajax import sharding

    devices = sharding.member_devices()
    return -(-CHUNK // devices) * devices


def fly(
    controller, vehicle, rows, flight, seed, weights=DEFAULT_WEIGHTS, progress=None, adjust=None
):
    """Metrics columns of every member row, in chunks of CHUNK (the last one padded);
    ``adjust(scenario)`` may change the stacked scenarios (tuned sensor gains)."""
    out = []
    size = chunk_size()
    for start in range(0, len(rows), size):
        part = rows.iloc[start : start + size]
        pad = size - len(part)
        padded = pd.concat([part, part.iloc[[-1] * pad]], ignore_index=True) if pad else part
        ens = ensemble.sharded(
            env_mod.build(
                flight, vehicle, padded.reset_index(drop=True), seed, CERTIFY_STREAM, "certify"
            )
        )
        if adjust is not None:
            ens = dataclasses.replace(ens, scenario=adjust(ens.scenario))
        costs, m = evaluate_members(controller, vehicle, ens, weights)
        cols = {
            "cost": costs,
            "tracking_deg2s": np.asarray(m.tracking_cost_deg2s)[:, POST],
            "crashed": m.crashed,
            "crash_reason": [CRASH_REASONS[int(r)] for r in np.asarray(m.crash_reason)],
            "roll_rms_deg": m.roll_rms_deg[:, POST],
            "pitch_rms_deg": m.pitch_rms_deg[:, POST],
            "fdi_false_alarms": m.fdi_false_alarms,
        }
        frame = pd.DataFrame({k: np.asarray(v) for k, v in cols.items()})
        out.append(frame.iloc[: len(part)])
        if progress is not None:
            progress(min(start + size, len(rows)), len(rows))
    return pd.concat(out, ignore_index=True)


def certify(
    controller,
    vehicle: VehicleParams,
    env: env_mod.Envelope,
    *,
    n: int = 2048,
    seed: int = 0,
    flight: ensemble.Flight | None = None,
    thresholds: Thresholds = Thresholds(),
    fdi: bool = False,
    progress=None,
    adjust=None,
    adversarial=None,
    corners: bool = True,
) -> Certificate:
    """Fly ``n`` envelope draws and (``corners``: ``[envelope] corners``) the corners with
    ``controller``; judge them (module doc).
    ``adversarial``: a tuning.adversary.Budget — its gradient ascents join the verdict (a crash
    it finds in a controllable case counts like a member's)."""
    flight = flight or ensemble.Flight()
    rows = annotate(members(env, n, seed, corners), vehicle)
    flown = fly(controller, vehicle, rows, flight, seed, progress=progress, adjust=adjust)
    table = pd.concat([rows.reset_index(drop=True), flown], axis=1)
    worst = np.maximum(table["roll_rms_deg"], table["pitch_rms_deg"])
    table["passed"] = ~table["crashed"] & (worst < thresholds.rms_deg)
    ok = table[table["feasible"]]
    reasons = []
    if not len(ok):
        reasons.append(
            "no member of the envelope is controllable (every fault set leaves hover "
            "infeasible): nothing to certify"
        )
    elif ok["passed"].mean() < thresholds.pass_rate:
        reasons.append(f"pass rate {ok['passed'].mean():.1%} < {thresholds.pass_rate:.1%}")
    if int(ok["crashed"].sum()) > thresholds.max_crashes:
        reasons.append(f"{int(ok['crashed'].sum())} crashes > {thresholds.max_crashes}")
    found = None
    if adversarial is not None and adversarial.starts > 0:
        from tuning import adversary

        found = annotate(
            adversary.search(controller, vehicle, env, flight, adversarial, seed, adjust=adjust),
            vehicle,
        )
        crashes = int(found[found["feasible"]]["crashed"].sum())
        if crashes and int(ok["crashed"].sum()) + crashes > thresholds.max_crashes:
            reasons.append(
                f"the adversarial search found {crashes} crash(es) in controllable cases"
            )
    if fdi and table["fdi_false_alarms"].mean() > thresholds.false_alarms:
        reasons.append(false_alarm_reason(table, thresholds.false_alarms))
    return Certificate(not reasons, tuple(reasons), table, thresholds, found)


def crashes_by_class(table: pd.DataFrame) -> pd.DataFrame:
    """Pass, crash and false-isolation counts by fault class × sensor preset × inertia band."""
    bands = pd.cut(
        table["inertia_scale"],
        [0.0, 0.85, 1.15, np.inf],
        labels=["low (< 0.85)", "nominal", "high (> 1.15)"],
    )
    g = table.assign(inertia=bands).groupby(
        ["fault_class", "sensors", "inertia"], observed=True, sort=True
    )
    return g.agg(
        members=("passed", "size"),
        passed=("passed", "sum"),
        crashes=("crashed", "sum"),
        infeasible=("feasible", lambda s: int((~s).sum())),
        false_isolations=("fdi_false_alarms", "sum"),
        median_cost=("cost", "median"),
    ).reset_index()


def false_alarm_reason(table: pd.DataFrame, limit: float) -> str:
    """The certificate's reason for too many false isolations, naming where they happen: the
    fault class × sensors × inertia band that holds most of them."""
    rate = table["fdi_false_alarms"].mean()
    by = crashes_by_class(table).sort_values("false_isolations", ascending=False).iloc[0]
    total = int(table["fdi_false_alarms"].sum())
    return (
        f"{rate:.3f} false isolations per flight > {limit} ({int(by.false_isolations)} of "
        f"{total} in {by.fault_class}, {by.sensors} sensing, inertia {by.inertia})"
    )


# --- outputs -----------------------------------------------------------------------------------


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
            f"x{row['inertia_scale']:.3f}, mass x{row['mass_scale']:.3f}; cost "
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


def _handling_lines(handling: dict | None) -> list[str]:
    if not handling:
        return []
    return [
        "## Handling qualities",
        "",
        f"The gains' fault-free loop ({hq.NOTE}, {handling['sensors']} sensing; "
        "hexajax/handling.py; against the final value; — : not settled):",
        "",
        *hq.table({"certified": handling}),
        "",
    ]
