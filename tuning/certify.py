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

import numpy as np
import pandas as pd

from hexajax import ensemble
from hexajax.analysis import fault_set_acai
from hexajax.fault_sets import FaultSet
from hexajax.metrics import CRASH_REASONS
from hexajax.vehicle import VehicleParams
from tuning import envelope as env_mod
from tuning.objective import POST, CostWeights, evaluate_members, overshoot_pct

CHUNK = 256  # members per compiled call: every certification of a controller shares one compile
CERTIFY_STREAM = 7_000_003  # noise keys never shared with a tuning split
DEFAULT_WEIGHTS = CostWeights()
TAIL = 0.1  # CVaR level reported: the mean cost of the worst 10 % of members
CONFIDENCE = 0.95  # of the draws' pass-rate lower bound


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
            **pass_rates_by_kind(ok),
            "crashes": int(ok["crashed"].sum()),
            "infeasible_crashes": int(t[~t["feasible"]]["crashed"].sum()),
            "median_cost": float(np.median(costs)) if len(costs) else float("nan"),
            "cvar10_cost": float(np.mean(tail)) if len(tail) else float("nan"),
            "worst_cost": float(costs[-1]) if len(costs) else float("nan"),
            "false_alarms_per_flight": float(t["fdi_false_alarms"].mean()),
            "overshoot_pct": member_overshoot(t),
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


def member_overshoot(table: pd.DataFrame) -> dict | None:
    """{axis: {median, p95}} of the members' fault-free overshoot [%] (tuning.objective
    .overshoot_pct: the manoeuvre's +5° steps before the fault, in wind and with the member's
    sensors; the handling flight is the same steps in calm air; 0 without tilt steps); None for
    a table without the columns."""
    out = {}
    for axis in ("roll", "pitch"):
        column = table.get(f"overshoot_{axis}_pct")
        values = np.asarray(column if column is not None else [], float)
        values = values[np.isfinite(values)]
        if not len(values):
            return None
        out[axis] = {
            "median": float(np.median(values)),
            "p95": float(np.percentile(values, 95)),
        }
    return out


def lower_bound(passed: int, n: int, confidence: float = CONFIDENCE) -> float:
    """One-sided Clopper–Pearson lower confidence bound on a pass probability from ``passed``
    of ``n`` draws (0 when none passed). Nominal: it treats the draws as independent, and a
    scrambled Sobol sequence is not (it covers the envelope more evenly than random draws)."""
    from scipy.stats import beta

    return float(beta.ppf(1.0 - confidence, passed, n - passed + 1)) if passed else 0.0


def pass_rates_by_kind(ok: pd.DataFrame) -> dict:
    """The pass rate of the controllable draws (an estimate of the probability of a pass over
    the envelope's distribution, with its lower confidence bound) and of the corners (the
    envelope's vertices, no sample of that distribution: they weigh the extremes 16 % of 608
    members at the default size). The verdict counts both (``certify``)."""
    draws, corners = ok[ok["kind"] == "draw"], ok[ok["kind"] == "corner"]
    n, passed = len(draws), int(draws["passed"].sum())
    return {
        "pass_rate_draws": passed / n if n else float("nan"),
        "pass_rate_draws_lower": lower_bound(passed, n) if n else float("nan"),
        "pass_rate_corners": float(corners["passed"].mean()) if len(corners) else float("nan"),
    }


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
    developed faults, yaw given up, at the member's mass over its rotor thrust scale to 0.1 %)."""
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
    hover = ensemble.hover_mass_scale(rows["mass_scale"], rows["thrust_scale"])
    rows["feasible"] = [feasible(f, m) for f, m in zip(rows["faults"], hover)]
    return rows


def chunk_size() -> int:
    """Members per compiled call: CHUNK, rounded up to split evenly over the devices."""
    from hexajax import sharding

    devices = sharding.member_devices()
    return -(-CHUNK // devices) * devices


def fly(
    controller,
    vehicle,
    rows,
    flight,
    seed,
    weights=DEFAULT_WEIGHTS,
    progress=None,
    adjust=None,
    chunk: int = 0,
):
    """Metrics columns of every member row, in chunks of ``chunk`` (0: CHUNK; the last one
    padded); ``adjust(scenario)`` may change the stacked scenarios (tuned sensor gains)."""
    out = []
    size = chunk or chunk_size()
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
        overshoot = np.asarray(overshoot_pct(m))
        cols = {
            "cost": costs,
            "tracking_deg2s": np.asarray(m.tracking_cost_deg2s)[:, POST],
            "crashed": m.crashed,
            "crash_reason": [CRASH_REASONS[int(r)] for r in np.asarray(m.crash_reason)],
            "roll_rms_deg": m.roll_rms_deg[:, POST],
            "pitch_rms_deg": m.pitch_rms_deg[:, POST],
            "fdi_false_alarms": m.fdi_false_alarms,
            "fdi_rotors": m.fdi_rotors,
            # before the fault: the manoeuvre's +5° steps, in the member's wind and sensing
            "overshoot_roll_pct": overshoot[:, 0],
            "overshoot_pitch_pct": overshoot[:, 1],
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
    chunk: int = 0,
) -> Certificate:
    """Fly ``n`` envelope draws and (``corners``: ``[envelope] corners``) the corners with
    ``controller``; judge them (module doc). ``chunk``: members per compiled call (0: CHUNK; a
    tune passes its own, tuning/chunks.py, to share its compiled flight).
    ``adversarial``: a tuning.adversary.Budget — its gradient ascents join the verdict (a crash
    it finds in a controllable case counts like a member's)."""
    flight = flight or ensemble.Flight()
    rows = annotate(members(env, n, seed, corners), vehicle)
    flown = fly(
        controller, vehicle, rows, flight, seed, progress=progress, adjust=adjust, chunk=chunk
    )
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
        reasons.append(false_alarm_reason(table, thresholds.false_alarms, vehicle.n_rotors))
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


def false_alarm_reason(table: pd.DataFrame, limit: float, n_rotors: int) -> str:
    """The certificate's reason for too many false isolations, naming where they happen: the
    fault class × sensors × inertia band that holds most of them."""
    rate = table["fdi_false_alarms"].mean()
    by = crashes_by_class(table).sort_values("false_isolations", ascending=False).iloc[0]
    total = int(table["fdi_false_alarms"].sum())
    return (
        f"{rate:.3f} false isolations per flight > {limit} ({int(by.false_isolations)} of "
        f"{total} in {by.fault_class}, {by.sensors} sensing, inertia {by.inertia}"
        f"{falsely_isolated(table, n_rotors)})"
    )


def falsely_isolated(table: pd.DataFrame, n: int) -> str:
    """Which healthy rotor (of ``n``) the detector switches off most often, with the member's
    first faulty rotor (``; rotor 2 isolated with rotor 5 faulty in 9 of 14 flights``): rotor
    numbers, not positions (PX4's motor order is not ring order). A faulty rotor isolated
    before its onset counts in the rate but is not named here. Empty where none is named."""
    where: dict[str, int] = {}
    flights = 0
    for faults, mask, count in zip(table["faults"], table["fdi_rotors"], table["fdi_false_alarms"]):
        if not count:
            continue
        flights += 1
        faulty = FaultSet.parse(faults, n).rotors
        cause = f" with rotor {faulty[0]} faulty" if faulty else " in a fault-free flight"
        for r in range(1, n + 1):
            if int(mask) >> (r - 1) & 1 and r not in faulty:
                name = f"rotor {r} isolated{cause}"
                where[name] = where.get(name, 0) + 1
    if not where:
        return ""
    name, times = max(where.items(), key=lambda kv: kv[1])
    return f"; {name} in {times} of {flights} flights"
