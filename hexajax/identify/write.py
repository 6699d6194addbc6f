"""The files of ``hexajax identify``: vehicle.toml, envelope.toml, identification.json,
REPORT.md and figures (docs/identification.md says what each holds)."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np

from hexajax import tomlfile
from hexajax.config import vehicle_table
from hexajax.identify import model
from hexajax.identify.run import Identification, envelope_table

CHANNELS = (
    "angular_acceleration_x",
    "angular_acceleration_y",
    "angular_acceleration_z",
    "specific_force_z",
)


def parameters_table(result: Identification) -> dict:
    return {
        k: {
            "value": v,
            "stderr": None if not np.isfinite(result.stderr[k]) else result.stderr[k],
            "unit": model.declaration(k).unit,
            "source": result.source[k],
        }
        for k, v in result.values.items()
    }


def write(result: Identification, out: Path, k_sigma: float, inputs: list[str]) -> list[str]:
    """Write every output into ``out`` (a fresh directory); the names written."""
    vehicle = vehicle_table(result.vehicle)
    header = (
        "Identified by hexajax identify from "
        + ", ".join(inputs)
        + "\nValues, standard errors and sources: identification.json"
    )
    (out / "vehicle.toml").write_text(tomlfile.dumps({"vehicle": vehicle}, header))
    envelope = envelope_table(result, k_sigma)
    note = textwrap.fill(
        f"The identified vehicle's uncertainty as a tuning envelope: inertia_scale spans "
        f"1 ± {k_sigma:g} σ of the least certain fitted inertia, thrust_scale and "
        "motor_lag_scale those of the thrust coefficient and the motor bandwidth (a held "
        "parameter: none); the mass is given, not identified; the faults are the default "
        "ones that leave this vehicle's hover controllable. Wind and sensing are the default "
        "envelope's, sized for a 1.5 kg hexacopter: set them for yours "
        "(docs/identification.md).",
        96,
    )
    note += "\nUse: hexajax tune|certify --config vehicle.toml --envelope envelope.toml"
    (out / "envelope.toml").write_text(tomlfile.dumps({"envelope": envelope}, note))
    n = result.vehicle.n_rotors
    doc = {
        "inputs": inputs,
        "segments": [{"log": log, "start_s": a, "end_s": b} for log, a, b in result.segments],
        "samples": result.samples,
        "parameters": parameters_table(result),
        "command_map": {
            "form": "rotor speed target = sqrt(health) * rotor_speed_max * sqrt(idle^2 + "
            "(1 - idle^2) (f u^2 + (1 - f) u)), u the normalised command (0..1) delayed by "
            "command_delay; the rotor speed W follows it through a first-order lag "
            "(motor_bandwidth up, motor_bandwidth * motor_spin_down_ratio down); thrust = "
            "thrust_coeff * W^2; reaction torque about z = the rotor's spin sign * "
            "(moment_coeff * W^2 + rotor_inertia * dW/dt); the logged specific force lags the "
            "body's by accel_lag (first order)",
            "rotor_speed_max": result.values["rotor_speed_max"],
            "idle": result.values["command_idle"],
            "thr_mdl_fac": result.values["thr_mdl_fac"],
            "command_delay_s": result.values["command_delay"],
        },
        "health": [
            {
                "rotor": i + 1,
                "value": result.values[f"health_{i + 1}"],
                "stderr": parameters_table(result)[f"health_{i + 1}"]["stderr"],
                "source": result.source[f"health_{i + 1}"],
            }
            for i in range(n)
        ],
        "held_out": result.metrics,
        "equation_error": {
            "tau_s": result.equation_error.tau,
            "delay_s": result.equation_error.delay,
            "thrust_polynomial_N": list(map(float, result.equation_error.poly)),
            "inertia": list(map(float, result.equation_error.inertia)),
            "r2_thrust_fit": result.equation_error.r2_thrust,
            "health": list(map(float, result.equation_error.health)),
        },
        "vehicle": vehicle,
        "envelope": envelope,
        "warnings": result.warnings,
        "notes": result.notes,
    }
    (out / "identification.json").write_text(json.dumps(_finite(doc), indent=2, allow_nan=False))
    (out / "REPORT.md").write_text(report(result, inputs, envelope))
    figures(result, out)
    return [
        "vehicle.toml",
        "envelope.toml",
        "identification.json",
        "REPORT.md",
        "held_out.png",
        "thrust_curve.png",
        "health.png",
    ]


def _finite(value):
    """``value`` with every NaN or infinity as None (JSON has neither): an R² of a channel
    that never varied is undefined."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def _r2(m: dict, k: str) -> str:
    return f"{m[k]['r2']:.3f}" if k in m and np.isfinite(m[k]["r2"]) else "—"


def report(result: Identification, inputs: list[str], envelope: dict) -> str:
    ee, oe = result.metrics["equation error"], result.metrics["output error"]
    lines = [
        "# Identification",
        "",
        f"Logs: {', '.join(inputs)}. Airborne segments: {len(result.segments)}; "
        f"{result.samples['fit']:,} samples fitted, {result.samples['held out']:,} held out "
        "(every fifth 2 s block, never fitted).",
        "",
        "## Held-out fit (predicted from the logged commands alone)",
        "",
        "| channel | R² equation error (anchors) | R² output error (hexajax) | RMSE output error |",
        "|---|---|---|---|",
    ]
    for k in sorted(oe):
        rmse = oe[k]["rmse"]
        lines.append(f"| {k} | {_r2(ee, k)} | {_r2(oe, k)} | {rmse:.4g} |")
    lines += [
        "",
        "Angular acceleration is the derivative of the low-passed gyro; gyro_change is "
        "the change of the gyro over 0.25 s windows simulated from their first sample.",
        "",
        "## Parameters",
        "",
        "Standard errors are statistical (a sandwich estimate over windows): they do not "
        "include the model's own error, which the held-out figures above measure.",
        "",
        "| parameter | value | standard error | unit | source |",
        "|---|---|---|---|---|",
    ]
    for k, row in parameters_table(result).items():
        se = "—" if row["stderr"] is None else f"{row['stderr']:.3g}"
        lines.append(f"| {k} | {row['value']:.5g} | {se} | {row['unit']} | {row['source']} |")
    lines += [
        "",
        f"Command delay: {result.values['command_delay'] * 1e3:.1f} ms. "
        "Envelope: "
        + ", ".join(
            f"{k} {envelope[k][0]:.3f} to {envelope[k][1]:.3f}"
            for k in ("inertia_scale", "thrust_scale", "motor_lag_scale")
        )
        + ".",
        "",
    ]
    if result.warnings:
        lines += ["## Warnings", ""] + [f"- {w}" for w in result.warnings] + [""]
    if result.notes:
        lines += ["## Assumed", ""] + [f"- {n}" for n in result.notes] + [""]
    return "\n".join(lines)


def figures(result: Identification, out: Path) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(CHANNELS), 1, figsize=(8, 8), sharex=True)
    for ax, k in zip(axes, CHANNELS):
        measured, predicted = result.series[k]
        m = min(len(measured), 3000)
        ax.plot(measured[:m], lw=0.8, label="measured")
        ax.plot(predicted[:m], lw=0.8, label="output error")
        ax.set_ylabel(k.replace("_", " "), fontsize=7)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("held-out sample")
    fig.tight_layout()
    fig.savefig(out / "held_out.png", dpi=110)
    plt.close(fig)

    u = np.linspace(0.0, 1.0, 101)
    theta = {k: np.float64(v) for k, v in result.values.items()}
    speed = np.asarray(model.rotor_command(theta, u))
    fig, ax = plt.subplots(figsize=(6, 4))
    poly = result.equation_error.poly
    ax.plot(u, poly[0] + poly[1] * u + poly[2] * u**2, label="equation error polynomial")
    ax.plot(u, result.values["thrust_coeff"] * speed**2, label="output error map")
    ax.set_xlabel("normalised command u")
    ax.set_ylabel("rotor thrust [N]")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "thrust_curve.png", dpi=110)
    plt.close(fig)

    n = result.vehicle.n_rotors
    h = [result.values[f"health_{i + 1}"] for i in range(n)]
    err = [result.stderr[f"health_{i + 1}"] for i in range(n)]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.bar(range(1, n + 1), h, yerr=np.nan_to_num(err), capsize=4)
    ax.axhline(1.0, color="k", lw=0.6)
    ax.set_xlabel("rotor")
    ax.set_ylabel("effectiveness α")
    fig.tight_layout()
    fig.savefig(out / "health.png", dpi=110)
    plt.close(fig)
