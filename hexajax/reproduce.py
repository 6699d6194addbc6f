"""Reproduction of the paper's §4 numerical example: TDC vs PID under F1 + F1 + F2 faults.

Four flights of the same scenario (docs/physics.md §6): ``tdc_wind``, ``tdc_calm``, ``pid_calm``
(the paper's PID case) and ``pid_wind`` (the case the paper says diverges). Each controller's
calm and windy flights run in one vmapped call (two calls in all: the controller kind is a
static choice that selects code).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import numpy as np

from hexajax import interrupt, io, plotting, rundir
from hexajax.analysis import thrust_margins
from hexajax.config import vehicle_table
from hexajax.control import PID, TDC
from hexajax.faults import ABRUPT, INCIPIENT_RATE, fault_gain
from hexajax.rollout import member, simulate_ensemble, stack
from hexajax.scenario import Scenario
from hexajax.schema import POST_FAULT_MIN_S
from hexajax.sensors import Sensors, with_values
from hexajax.vehicle import VehicleParams

RUNS = ("tdc_wind", "tdc_calm", "pid_calm", "pid_wind")
WINDOW_NAMES = ("nominal", "after_fault_1", "after_fault_2", "after_fault_3")
RECOVERY_CLAIM_S = 4.0  # "within 3–4 seconds"
ALTITUDE_HELD_M = 1.0  # altitude "maintained": max deviation after the faults below this
PID_LOST_DEG = 10.0  # PID "fails to track": error beyond this (or a crash) after the first F1


def fly(
    duration: float = 50.0, tdc=None, seed: int = 0, decimation: int = 2, vehicle=None, sensors=None
):
    """The four flights; returns {run name: Trajectory} (with streamed metrics). ``sensors``
    (hexajax.sensors.Sensors): what the controllers read (None: the true state)."""
    vehicle = vehicle or VehicleParams.default()
    tdc = tdc if tdc is not None else TDC.paper(vehicle)
    batch = stack(
        [
            dataclasses.replace(Scenario.paper(vehicle, duration, wind=w), sensors=sensors)
            for w in (True, False)
        ]
    )
    key = jax.random.PRNGKey(seed)
    keys = np.stack([np.asarray(key)] * 2)  # same turbulence for every windy flight
    out = {}
    for name, controller in (("tdc", tdc), ("pid", PID.paper(vehicle))):
        trajs = simulate_ensemble(
            vehicle, controller, batch, keys, record=True, decimation=decimation
        )
        out[f"{name}_wind"], out[f"{name}_calm"] = member(trajs, 0), member(trajs, 1)
        interrupt.check()
    return {name: out[name] for name in RUNS}


def metrics_table(trajectories) -> dict:
    return {name: io.metrics_dict(t.metrics, WINDOW_NAMES) for name, t in trajectories.items()}


def _window(metrics, name):
    return next(w for w in metrics["windows"] if w["name"] == name)


def _fmt(x, unit="", digits=2):
    return "—" if x is None else f"{x:.{digits}f}{unit}"


FAULT_ONSETS = (10.0, 20.0, 30.0)  # [s] the paper's three faults
# Flight time each claim's evidence needs: the nominal window 6-10 s; 1 s after the first fault
# (PID lost); recovery within 4 s plus its 1 s hold after the third fault; 1 s after it.
EVIDENCE_END = {
    1: 10.0,
    2: FAULT_ONSETS[0] + POST_FAULT_MIN_S,
    3: FAULT_ONSETS[2] + RECOVERY_CLAIM_S + 1.0,
    4: FAULT_ONSETS[2] + POST_FAULT_MIN_S,
}
EVIDENCE_END[5] = max(EVIDENCE_END[3], EVIDENCE_END[4])


def verdict(held, reason="") -> str:
    if held is None:
        return "not tested"
    return "held" if held else f"NOT held: {reason}" if reason else "NOT held"


def _crash(m, who: str) -> str:
    return f"{who} crashed ({m['crash_reason']}) at {_fmt(m['crash_time_s'], ' s')}"


def claims(metrics: dict, duration: float = 50.0) -> list[dict]:
    """Each claim of §4 with the measured figure, whether it held (``held`` None: not tested,
    because the flight ends before the claim's evidence) and, when it did not, the ``reason``
    read from the measured figures."""
    tdc, tdc_calm, pid = metrics["tdc_wind"], metrics["tdc_calm"], metrics["pid_calm"]
    rows = _claims(tdc, tdc_calm, pid, metrics)
    for number, row in enumerate(rows, start=1):
        if duration < EVIDENCE_END[number]:
            row["held"] = None
            row["measured"] = (
                (f"not tested: needs a flight of at least {EVIDENCE_END[number]:g} s")
                + "; "
                + row["measured"]
            )
    return rows


def _claims(tdc, tdc_calm, pid, metrics) -> list[dict]:
    rows = []

    def crashed_early(m):  # a crash after the nominal window (the PID's, after F1) is claim 2's
        return m["crashed"] and m["crash_time_s"] < _window(m, "nominal")["t_end"]

    def nominal_ok(m):
        return _window(m, "nominal")["recovery_time_s"] is not None and not crashed_early(m)

    nom = [_window(m, "nominal") for m in (tdc_calm, pid)]
    missed = [
        f"{who} crashed" if crashed_early(m) else f"{who} never within 1° for 1 s in 6–10 s"
        for who, m in (("TDC", tdc_calm), ("PID", pid))
        if not nominal_ok(m)
    ]
    rows.append(
        dict(
            claim="1. Before the faults both controllers track the 5° pitch and roll commands",
            measured=(
                f"6–10 s, max abs. error roll/pitch: TDC {_fmt(nom[0]['roll_max_abs_deg'])}/"
                f"{_fmt(nom[0]['pitch_max_abs_deg'])}°, PID {_fmt(nom[1]['roll_max_abs_deg'])}/"
                f"{_fmt(nom[1]['pitch_max_abs_deg'])}° (calm); within 1° from "
                f"{_fmt(nom[0]['recovery_time_s'], ' s')} (TDC) and "
                f"{_fmt(nom[1]['recovery_time_s'], ' s')} (PID) after 6 s"
            ),
            held=nominal_ok(tdc_calm) and nominal_ok(pid),
            reason="; ".join(missed),
        )
    )

    f1 = _window(pid, "after_fault_1")
    lost = pid["crashed"] and pid["crash_time_s"] is not None and pid["crash_time_s"] < 20.0
    lost = lost or max(f1["roll_max_abs_deg"] or 0, f1["pitch_max_abs_deg"] or 0) > PID_LOST_DEG
    rows.append(
        dict(
            claim="2. Once the F1 fault occurs the PID fails: attitude diverges, altitude drops",
            measured=(
                f"PID (calm) after 10 s: max abs. error roll {_fmt(f1['roll_max_abs_deg'])}°, "
                f"pitch {_fmt(f1['pitch_max_abs_deg'])}°, altitude deviation "
                f"{_fmt(f1['altitude_max_dev_m'], ' m')}; crash ({pid['crash_reason']}) at "
                f"{_fmt(pid['crash_time_s'], ' s')}"
            ),
            held=bool(lost),
            reason=(
                f"the PID neither crashed before 20 s nor exceeded {PID_LOST_DEG:g}° of error "
                "after the first F1"
            ),
        )
    )

    windows = [w for w in tdc["windows"] if w["name"] != "nominal" and w["t_end"] > w["t_start"]]
    recov = [w["recovery_time_s"] for w in windows]
    ok = all(r is not None and r <= RECOVERY_CLAIM_S for r in recov) and not tdc["crashed"]
    slow = [
        f"{w['name']} {'never' if r is None else _fmt(r, ' s')}"
        for w, r in zip(windows, recov)
        if r is None or r > RECOVERY_CLAIM_S
    ]
    why3 = [_crash(tdc, "TDC")] if tdc["crashed"] else []
    if slow:
        why3.append(f"not within 1° for 1 s in {RECOVERY_CLAIM_S:g} s: " + ", ".join(slow))
    rows.append(
        dict(
            claim="3. With TDC, pitch and roll return to the command within 3–4 s after each fault",
            measured="TDC (wind) recovery to within 1° for 1 s: "
            + ", ".join(f"{w['name']} {_fmt(w['recovery_time_s'], ' s')}" for w in windows)
            + " (— = not recovered before the next fault or the end)",
            held=ok,
            reason="; ".join(why3),
        )
    )

    alt = [w["altitude_max_dev_m"] for w in windows]
    rows.append(
        dict(
            claim="4. With TDC the altitude is held despite the faults",
            measured="TDC (wind) max altitude deviation: "
            + ", ".join(f"{w['name']} {_fmt(a, ' m')}" for w, a in zip(windows, alt)),
            held=all(a is not None and a < ALTITUDE_HELD_M for a in alt),
            reason="max deviation ≥ "
            + f"{ALTITUDE_HELD_M:g} m or not flown in "
            + ", ".join(
                f"{w['name']} ({_fmt(a, ' m')})"
                for w, a in zip(windows, alt)
                if a is None or a >= ALTITUDE_HELD_M
            ),
        )
    )

    calm_windows = [w for w in tdc_calm["windows"] if w["name"] != "nominal"]
    rows.append(
        dict(
            claim="5. TDC does this in wind shear, gust and turbulence",
            measured=(
                f"TDC wind: crashed {tdc['crashed']}, roll RMS after faults "
                + ", ".join(_fmt(w["roll_rms_deg"], "°") for w in windows)
                + "; calm: "
                + ", ".join(_fmt(w["roll_rms_deg"], "°") for w in calm_windows)
                + f"; PID in the same wind: crashed {metrics['pid_wind']['crashed']} at "
                + _fmt(metrics["pid_wind"]["crash_time_s"], " s")
            ),
            held=(not tdc["crashed"]) and rows[2]["held"] and rows[3]["held"],
            reason="; ".join(
                [_crash(tdc, "TDC in wind")] * tdc["crashed"]
                + [f"claim {k + 1} not held in wind" for k in (2, 3) if not rows[k]["held"]]
            ),
        )
    )
    return rows


def fault_profile_figure(duration):
    """Fig. 5: α(t) of an abrupt F1 and an incipient F2 (α = 0.5) on a sine reference."""
    import matplotlib.pyplot as plt

    t = np.linspace(0.0, 20.0, 2001)
    ref = 1.0 + 0.2 * np.sin(2 * np.pi * t / 4.0)
    with plt.rc_context(plotting.STYLE):
        fig, axes = plt.subplots(2, 1, figsize=(6.5, 4.0), sharex=True)
        for ax, (label, alpha, rate) in zip(
            axes,
            (
                ("F1 abrupt (α = 0)", 0.0, ABRUPT),
                (f"F2 incipient (α = 0.5, a = {INCIPIENT_RATE} 1/s)", 0.5, INCIPIENT_RATE),
            ),
        ):
            gain = np.asarray(fault_gain(t, 5.0, alpha, rate))
            ax.plot(t, ref, "--", label="nominal torque μⁿ")
            ax.plot(t, gain * ref, label="faulty torque α(t) μⁿ")
            ax.plot(t, gain, ":", label="α(t)")
            ax.set_ylabel("motor torque [-]")
            ax.set_title(label)
            ax.legend(ncol=3, loc="lower left")
        axes[-1].set_xlabel("time since start [s] (onset at 5 s)")
        fig.tight_layout()
    return fig


def _gains_line(tdc, gains_source):
    if gains_source is None:
        return ""
    g = tdc.gains
    pairs = ", ".join(
        f"{n} = {float(np.asarray(getattr(g, n))[0]):.4g}/{float(np.asarray(getattr(g, n))[1]):.4g}"
        for n in ("omega_n", "zeta", "b_hat_inv", "tau")
    )
    return (
        f"**TDC gains from `{gains_source}`** (roll/pitch: {pairs}); the PID keeps the "
        "paper's gains."
    )


def _sensing_line(sensors: str) -> str:
    if sensors == "ideal":
        return "Sensing: the true state (as in the paper)."
    return (
        f"Sensing: the `{sensors}` preset (hexajax/sensors.py: IMU noise, vibration, "
        "estimator, latency)."
    )


def margins_line(margins: dict) -> str:
    """The vehicle's thrust margins (``analysis.thrust_margins``) as a sentence of a report."""
    need = margins["faults_min_thrust_to_weight"]
    return (
        f"Vehicle: T/W {margins['thrust_to_weight']:.2f}, hover throttle Ω_hover/Ω_max "
        f"{margins['hover_throttle']:.2f}; once the faults have developed, ACAI with yaw "
        f"given up {margins['faults_acai_no_yaw']:.3g} (needs T/W ≥ "
        f"{'∞' if need is None else format(need, '.2f')})."
    )


def write_report(
    out: Path,
    metrics: dict,
    rows: list[dict],
    duration: float,
    wall_s: float,
    tdc=None,
    gains_source=None,
    sensors="ideal",
    margins=None,
):
    option = f" --gains {gains_source}" if gains_source else ""
    option += f" --sensors {sensors}" if sensors != "ideal" else ""
    lines = [
        "# Reproduction of Lee, Choi & Shim §4 (TDC vs PID under rotor faults)",
        "",
        f"Command: `hexajax reproduce --duration {duration:g}{option}`; wall time {wall_s:.1f} s.",
        _gains_line(tdc, gains_source),
        "Scenario: climb to 10 m, +5° pitch at 3 s, +5° roll at 5 s; motor 3 F1 at 10 s, motor 1"
        " F1 at 20 s, motor 4 F2 (α = 0.5, incipient) at 30 s; paper gains (TDC ω_n = 1.5/1.0,"
        " ζ = 0.9, τ = 5, B̂⁻¹ = [Ixx, Iyy]; PID K_φ = 0.5, K_p = 1.0, K_θ = 0.2, K_q = −0.5);"
        " wind = shear W20 5 m/s, 1−cos gust (3, 2, 0) m/s at 15–17 s, light Dryden turbulence.",
        _sensing_line(sensors),
        margins_line(margins) if margins else "",
        "",
        "| claim | measured | verdict |",
        "|---|---|---|",
    ]
    lines += [
        f"| {r['claim']} | {r['measured']} | {verdict(r['held'], r.get('reason'))} |" for r in rows
    ]
    lines += [
        "",
        "## Runs",
        "",
        "| run | crashed | crash time [s] | final yaw rate [rad/s] |",
        "|---|---|---|---|",
    ]
    for name, m in metrics.items():
        lines.append(
            f"| {name} | {m['crashed']} | {_fmt(m['crash_time_s'])} | "
            f"{_fmt(m['yaw_rate_final_rad_s'])} |"
        )
    lines += [
        "",
        "Figures: `fig05_fault_profiles.png`, `fig10_11_pid_calm.png` (PID, longitudinal and"
        " lateral states), `fig12_13_tdc_wind.png` (TDC), `fig14_tdc_rotor_speeds.png`,"
        " `fig15_wind.png`. Fault onsets are dotted red lines, labelled with the fault and rotor.",
        "",
        'A verdict "NOT held" states what the measured figures missed. Model factors that'
        " work against the paper's claims here: the allocation is fault-unaware (a dead rotor is"
        " still commanded), and after the double F1 fault the vehicle gives up yaw and spins up:"
        " holding 5°/5° while spinning at ~12 rad/s needs gyroscopic moments of ~0.7 N m, most of"
        " the remaining control authority.",
    ]
    (out / "REPORT.md").write_text("\n".join(lines) + "\n")


def reproduce(
    out: Path,
    duration: float = 50.0,
    force: bool = False,
    tdc=None,
    gains_source=None,
    vehicle=None,
    inputs=(),
    sensors: str = "ideal",
    sensor_gains: dict | None = None,
) -> list[dict]:
    """Fly the four runs and write figures, metrics.json and REPORT.md to ``out``. ``tdc``
    replaces the paper's TDC (e.g. tuned gains read from ``gains_source``); ``vehicle`` the
    default vehicle (recorded in metrics.json); ``sensors`` the sensor preset flown, with the
    tuned ``sensor_gains`` {field: value} of a gains file (ideal sensing reads the truth)."""
    import time

    with rundir.staged(out, force=force, command="reproduce", inputs=inputs) as tmp:
        start = time.perf_counter()
        model = (
            None if sensors == "ideal" else with_values(Sensors.preset(sensors), sensor_gains or {})
        )
        trajectories = fly(duration, tdc, vehicle=vehicle, sensors=model)
        jax.block_until_ready(trajectories)
        wall = time.perf_counter() - start
        metrics = metrics_table(trajectories)
        rows = claims(metrics, duration)
        vehicle = vehicle or VehicleParams.default()
        onsets = plotting.flight_events(Scenario.paper(vehicle, duration).faults, duration)
        margins = thrust_margins(vehicle, Scenario.paper(vehicle, duration).faults, duration)
        recorded = dict(metrics, vehicle=vehicle_table(vehicle), sensors=sensors, **margins)
        io.write_json(recorded, tmp / "metrics.json")
        plotting.save(fault_profile_figure(duration), tmp / "fig05_fault_profiles.png")
        plotting.save(
            plotting.paper_states(trajectories["pid_calm"], onsets, "PID, no wind"),
            tmp / "fig10_11_pid_calm.png",
        )
        plotting.save(
            plotting.paper_states(trajectories["tdc_wind"], onsets, "TDC, wind"),
            tmp / "fig12_13_tdc_wind.png",
        )
        faults = Scenario.paper(vehicle, duration).faults
        plotting.save(
            plotting.rotor_speeds(trajectories["tdc_wind"], onsets, "TDC, wind", faults, duration),
            tmp / "fig14_tdc_rotor_speeds.png",
        )
        plotting.save(
            plotting.wind_components(trajectories["tdc_wind"], "wind (TDC run)", onsets),
            tmp / "fig15_wind.png",
        )
        write_report(tmp, metrics, rows, duration, wall, tdc, gains_source, sensors, margins)
    return rows


__all__ = ["RUNS", "WINDOW_NAMES", "claims", "fly", "reproduce"]
