"""Identification from logs to an identified vehicle: read, segment, split, equation error,
output error, uncertainty, held-out validation. Computation only: ``hexajax.identify.write``
turns the result into files."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from hexajax import fields, interrupt, logs
from hexajax.identify import data, equation_error, model, output_error
from hexajax.identify.equation_error import r2
from hexajax.logs import LogError
from hexajax.logs.flightlog import Segment
from hexajax.vehicle import VehicleParams

GEOMETRY_TOLERANCE = 0.1  # log's rotor positions against the vehicle's, in hub radii
MIN_COMMAND_HZ = 50.0  # slower command logs do not show the motor lag
MAX_ROUNDS = 4  # output-error fits, each holding what the last one did not determine
ACCEL_LAG_START_S = 0.01  # the output error's start for accel_lag (its prior, 0, is held)


HOLDABLE = tuple(model.PARAMETERS) + tuple(f"health_{i}" for i in range(1, 13))


@dataclasses.dataclass(frozen=True)
class Options:
    """The ``[identify]`` table of a config (``schema.read``), or the command line's options."""

    hold: tuple[str, ...] = fields.declared(
        (), doc="parameters held at the [vehicle]'s values", choices=HOLDABLE
    )
    k_sigma: float = fields.declared(
        3.0, 0.5, 10.0, "σ", "the envelope spans the identified values ± k_sigma standard errors"
    )


@dataclasses.dataclass
class Identification:
    values: dict  # every parameter name -> value
    stderr: dict  # name -> standard error (nan where held)
    source: dict  # name -> "output error" | "prior: <why>"
    equation_error: equation_error.Result
    metrics: dict  # "equation error" / "output error" -> channel -> {r2, rmse}
    vehicle: VehicleParams
    warnings: list[str]
    notes: list[str]
    segments: list[tuple[str, float, float]]  # (log, start, end) [s]
    samples: dict  # "fit" / "held out" -> count
    series: dict  # figures' data: held-out predicted/measured, thrust curve points
    loss: float


def check_geometry(streams: logs.Streams, vehicle: VehicleParams) -> None:
    """A log that says where its rotors are must agree with the vehicle flown."""
    if streams.positions is None:
        return
    n = vehicle.n_rotors
    if len(streams.positions) != n:
        raise LogError(
            f"{streams.name}: the log's vehicle has {len(streams.positions)} rotors, "
            f"the vehicle given has {n} (give its [vehicle] with --config)"
        )
    ours = np.asarray(vehicle.rotor_positions())[:, :2]
    radius = float(np.max(np.linalg.norm(ours, axis=1)))
    off = np.linalg.norm(streams.positions - ours, axis=1) / radius
    if np.any(off > GEOMETRY_TOLERANCE) or np.any(
        streams.spin_signs != np.asarray(vehicle.spin_signs)
    ):
        i = int(np.argmax(off))
        raise LogError(
            f"{streams.name}: rotor {i + 1} of the log is at "
            f"({streams.positions[i, 0]:.3f}, {streams.positions[i, 1]:.3f}) m (FLU), "
            f"the vehicle's at ({ours[i, 0]:.3f}, {ours[i, 1]:.3f}) m, or spins the other "
            "way: give the vehicle's [vehicle] with --config"
        )


def _structurally_held(vehicle, has_rpm, has_velocity, hold) -> dict:
    """Names the log cannot determine whatever it holds, with the reason."""
    held = {k: "held by the user" for k in hold}
    if not has_rpm:
        held.setdefault(
            "rotor_speed_max",
            "no rotor speeds in the log: only b Ω_max² is identifiable, so Ω_max is the vehicle's",
        )
    if not has_velocity:
        held.setdefault("rotor_drag_coeff", "no velocity in the log")
    for a in "xyz":  # each window starts from the measured gyro: its bias cancels
        held.setdefault(
            f"gyro_bias_{a}",
            "a constant gyro bias does not change angular "
            "acceleration; hexajax's estimator removes it in flight",
        )
    if "moment_coeff" not in held and "inertia_zz" not in held:
        held["inertia_zz"] = (
            "yaw gives only d / I_zz: I_zz is the vehicle's (hold moment_coeff instead to fit I_zz)"
        )
    return held


def identify(
    log_specs: list[tuple[str, tuple[float, float] | None]],
    vehicle: VehicleParams,
    options: Options = Options(),
    progress: Callable[[str], None] = lambda _: None,
) -> Identification:
    """Identify ``vehicle``'s parameters from logs (path, optional (start, end) [s] window)."""
    model.check_linear_motor(vehicle)
    warnings: list[str] = []
    notes: list[str] = []
    segments: list[Segment] = []
    has_rpm = has_velocity = True
    for path, window in log_specs:
        streams = logs.read(path)  # reported once read: a bad first log's error comes alone
        check_geometry(streams, vehicle)
        if streams.command.values.shape[1] != vehicle.n_rotors:
            raise LogError(
                f"{path}: {streams.command.values.shape[1]} rotor commands, the "
                f"vehicle has {vehicle.n_rotors} rotors (give its [vehicle] with --config)"
            )
        if streams.command.rate_hz < MIN_COMMAND_HZ:
            warnings.append(
                f"{path}: rotor commands logged at {streams.command.rate_hz:.0f} Hz: "
                "the motor lag is below what the log resolves and stays the vehicle's"
            )
            options = dataclasses.replace(
                options,
                hold=(*options.hold, "motor_bandwidth", "motor_spin_down_ratio", "command_delay"),
            )
        notes.extend(f"{path}: {n}" for n in streams.notes)
        found = logs.segments(streams, window)
        airborne = sum(x.duration for x in found)
        progress(f"read {path}: {len(found)} airborne segment(s), {airborne:.1f} s")
        has_rpm &= streams.rpm is not None
        has_velocity &= streams.velocity is not None
        segments.extend(found)
    prepared = data.prepare(segments)
    dt = prepared[0].segment.dt
    if sum((~p.held).sum() for p in prepared) * dt < 5.0:
        raise LogError(
            f"identify: {sum((~p.held).sum() for p in prepared) * dt:.1f} s of "
            "airborne log to fit; at least 5 s are needed"
        )

    interrupt.check()
    progress("equation error (the anchors' regressions)")
    ee = equation_error.fit(prepared, vehicle)
    u_all = np.concatenate([p.segment.command for p in prepared])
    u_range = (float(np.percentile(u_all, 1)), float(np.percentile(u_all, 99)))
    t_max, idle, f = equation_error.command_map(ee.poly, u_range)
    prior = model.prior(vehicle)
    start = dict(prior)
    start |= {
        "thrust_coeff": t_max / float(vehicle.rotor_speed_max) ** 2,
        "command_idle": idle,
        "thr_mdl_fac": f,
        "motor_bandwidth": 1.0 / ee.tau,
        "command_delay": ee.delay,
        "inertia_xx": float(ee.inertia[0]),
        "inertia_yy": float(ee.inertia[1]),
    }
    if ee.yaw_ratio > 0:
        start["moment_coeff"] = ee.yaw_ratio * start["thrust_coeff"]
    else:
        warnings.append(
            "the yaw regression has the wrong sign: the spin signs of the vehicle may "
            "be reversed; moment_coeff starts at the vehicle's"
        )
    from_stage_1 = {
        "thrust_coeff",
        "command_idle",
        "thr_mdl_fac",
        "command_delay",
        "motor_bandwidth",
        "inertia_xx",
        "inertia_yy",
        "moment_coeff",
    }
    held = _structurally_held(vehicle, has_rpm, has_velocity, options.hold)
    for k in held:
        start[k] = prior[k]

    fit_windows = data.windows(prepared, False, dt)
    scales = _channel_scales(fit_windows)
    names = model.names(vehicle.n_rotors)
    problem = output_error.Problem(
        base=vehicle,
        values=start,
        free=list(names),
        bounds={k: model.bounds(k, prior[k]) for k in names},
        dt=dt,
        preroll=int(round(data.PREROLL_S / dt)),
        scales=scales,
        mask=np.array([0.0 if k in held else 1.0 for k in names]),
    )
    compiled = output_error.Compiled(problem, fit_windows)
    z = problem.z0()
    if "accel_lag" not in held:  # from inside its range (at its prior 0 the fit cannot move it)
        lo, hi = problem.bounds["accel_lag"]
        z[names.index("accel_lag")] = model.to_z("accel_lag", ACCEL_LAG_START_S, lo, hi)
    decided: dict[str, float] = {}  # each name's excitation when it was last decided
    for round_ in range(MAX_ROUNDS):
        progress(
            f"output error: {fit_windows.count} windows of {data.WINDOW_S:g} s, "
            f"{len(output_error.fitted(problem))} free parameters"
        )
        z, loss = output_error.fit(problem, compiled, z, progress, adam=round_ == 0)
        z = np.array(z)
        values = {k: float(v) for k, v in problem.theta(jnp.asarray(z)).items()}
        cov = output_error.covariance(problem, compiled, jnp.asarray(z))
        # a value pressed against its range is not determined by the log within it either
        ratios = output_error.excitation(problem, values, cov)
        decided.update(ratios)
        unexcited = [k for k, r in ratios.items() if r > 1.0]
        weak = [
            k
            for k in output_error.fitted(problem)
            if k in unexcited or _at_edge(k, values[k], problem.bounds[k])
        ]
        if not weak:
            break
        for k in weak:  # held from the next round on (the last round refits once more)
            lo, hi = problem.bounds[k]
            held_at = min(max(start[k], lo), hi)
            stage = "equation error" if k in from_stage_1 else "the vehicle's value"
            clipped = " clipped to its range" if held_at != start[k] else ""
            held[k] = f"not determined by the output-error fit: {stage}{clipped}"
            warnings.append(
                f"{k}: not determined by the log (standard error, or a range edge); left at "
                f"{stage}{clipped}, {held_at:.4g}{_unit(k)}"
            )
            z[names.index(k)] = model.to_z(k, held_at, lo, hi)
        problem.mask = np.array([0.0 if k in held else 1.0 for k in names])
    # held values exactly as stated (the fit flew them through its bounded coordinate)
    for k in held:
        values[k] = min(max(start[k], problem.bounds[k][0]), problem.bounds[k][1])
    stderr = {k: float("nan") for k in values}
    for i, k in enumerate(output_error.fitted(problem)):
        stderr[k] = float(np.sqrt(max(cov[i, i], 0.0)))
    source = {k: ("held: " + held[k]) if k in held else "output error" for k in values}
    values, stderr = _normalise_health(values, stderr, vehicle.n_rotors)
    identified = model.vehicle_of({k: jnp.asarray(v) for k, v in values.items()}, vehicle)
    if source["command_idle"] != "output error":  # an extrapolated idle would clip the ESCs
        identified = identified.replace(rotor_speed_min=vehicle.rotor_speed_min)
    identified = jax_free(identified)
    interrupt.check()
    progress("held-out validation")
    metrics, series = validate(values, prepared, ee, dt, compiled)
    warnings += _fit_warnings(metrics)
    warnings += output_error.marginal(decided, set(held))
    samples = {
        "fit": int(sum((~p.held).sum() for p in prepared)),
        "held out": int(sum(p.held.sum() for p in prepared)),
    }
    spans = [(s.log, float(s.t[0]), float(s.t[-1])) for s in segments]
    return Identification(
        values,
        stderr,
        source,
        ee,
        metrics,
        identified,
        warnings,
        notes,
        spans,
        samples,
        series,
        loss,
    )


def _unit(name: str) -> str:
    unit = model.declaration(name).unit
    return "" if unit == "-" else f" {unit}"


def _at_edge(name: str, value: float, bounds) -> bool:
    """Within about 1 % of a bound (in the fit's own bounded coordinate)."""
    return abs(model.to_z(name, value, *bounds)) > 4.5


def _channel_scales(w: data.Windows) -> np.ndarray:
    """Each output channel's spread over the fitting windows (residuals are in these units)."""
    gyro = (w.gyro - w.gyro[:, :1]).reshape(-1, 3).std(0)
    dot = w.omega_dot.reshape(-1, 3).std(0)
    accel = w.accel.reshape(-1, 3).std(0)
    parts = [gyro, dot, accel] + (
        [w.rpm.reshape(-1, w.rpm.shape[-1]).std(0)] if w.rpm is not None else []
    )
    return np.maximum(np.concatenate(parts), 1e-3)


def _normalise_health(values, stderr, n):
    """Effectiveness relative to the median rotor; b (and d) carry the scale (the fit's values
    are relative to the geometric mean, ``model.fix_gauge``)."""
    h = np.array([values[f"health_{i + 1}"] for i in range(n)])
    scale = float(np.median(h))
    values = dict(values) | {f"health_{i + 1}": float(h[i] / scale) for i in range(n)}
    stderr = dict(stderr) | {f"health_{i + 1}": stderr[f"health_{i + 1}"] / scale for i in range(n)}
    for k in ("thrust_coeff", "moment_coeff"):
        values[k] *= scale
        stderr[k] *= scale
    return values, stderr


def jax_free(v: VehicleParams) -> VehicleParams:
    """``v`` with plain floats and numpy arrays (for tables and files)."""
    return v.replace(
        **{
            f.name: (float(x) if np.ndim(x) == 0 else np.asarray(x, float))
            for f in dataclasses.fields(v)
            for x in [getattr(v, f.name)]
        }
    )


MAIN_CHANNELS = ("angular_acceleration_x", "angular_acceleration_y", "specific_force_z")


def _fit_warnings(metrics: dict) -> list[str]:
    """What the held-out figures say against the fitted values."""
    out = []
    ee, oe = metrics["equation error"], metrics["output error"]
    for k in MAIN_CHANNELS:
        r2_oe, r2_ee = oe[k]["r2"], ee[k]["r2"]
        if not r2_oe > 0.0:
            out.append(
                f"held-out R² of {k} is {r2_oe:.3g}: the model predicts it no better than its "
                "mean; check the vehicle's geometry, spin signs and the log's units"
            )
        elif r2_oe < r2_ee - 0.05:
            out.append(
                f"output error predicts held-out {k} worse than equation error (R² {r2_oe:.3f} "
                f"against {r2_ee:.3f}): the model does not fit this log well"
            )
    return out


def envelope_table(result: Identification, k_sigma: float) -> dict:
    """The ``[envelope]`` of the identified vehicle's uncertainty, each scale 1 ± k σ (relative)
    within its limits: ``inertia_scale`` of the least certain fitted inertia (one scale acts on
    all three axes in hexajax's envelope), ``thrust_scale`` of the thrust coefficient,
    ``motor_lag_scale`` of the motor bandwidth (the time constant's relative σ to first order);
    a held parameter adds no spread. The default faults that leave hover controllable (a
    quadrotor loses no whole rotor and keeps hovering); the rest the default envelope's."""
    from hexajax.analysis import fault_set_acai
    from tuning import envelope

    def band(axis: str, names: tuple[str, ...]) -> list[float]:
        rel = [result.stderr[k] / result.values[k] for k in names if np.isfinite(result.stderr[k])]
        spread = k_sigma * max(rel, default=0.0)
        lo, hi = envelope.LIMITS[axis]
        return [max(lo, 1.0 - spread), min(hi, 1.0 + spread)]

    faults = [
        f
        for f in envelope.default_faults(result.vehicle.n_rotors)
        if fault_set_acai(f, result.vehicle)[1]
    ]
    return {
        "inertia_scale": band("inertia_scale", ("inertia_xx", "inertia_yy", "inertia_zz")),
        "mass_scale": [1.0, 1.0],
        "thrust_scale": band("thrust_scale", ("thrust_coeff",)),
        "motor_lag_scale": band("motor_lag_scale", ("motor_bandwidth",)),
        "faults": faults,
    }


def _score(measured, predicted) -> dict:
    return {
        "r2": r2(measured, predicted),
        "rmse": float(np.sqrt(np.mean((measured - predicted) ** 2))),
    }


def _segment_predictions(theta, vehicle, prepared, dt):
    """(rotor speeds, ω̇, specific force) of every segment from its commands, in one compiled
    call (segments padded to the longest with their last sample)."""
    longest = max(len(p.held) for p in prepared)

    def padded(x):
        return np.concatenate([x, np.repeat(x[-1:], longest - len(x), 0)])

    def inputs(p):
        s = p.segment
        vel = s.velocity if s.velocity is not None else np.zeros_like(s.gyro)
        return padded(s.command), padded(p.gyro_f), padded(vel)

    command, gyro, vel = (jnp.asarray(np.stack(x)) for x in zip(*map(inputs, prepared)))

    @jax.jit
    def predict(theta, command, gyro, vel):
        def one(c, g, u):
            spins, aims = model.rotor_speeds(theta, vehicle, c, dt)
            return (spins, *model.angular_acceleration(theta, vehicle, g, spins, u, aims, dt))

        return jax.vmap(one)(command, gyro, vel)

    out = [np.asarray(x, float) for x in predict(theta, command, gyro, vel)]
    return [tuple(x[i, : len(p.held)] for x in out) for i, p in enumerate(prepared)]


def validate(values: dict, prepared, ee, dt, compiled: output_error.Compiled) -> tuple[dict, dict]:
    """Held-out R² and RMSE per channel for both stages, predicted from the commands alone
    (rotor speeds from the segment's start on); angular acceleration and specific force are
    low-passed as the measurements are. The held-out windows fly the fit's compiled model."""
    vehicle = compiled.base
    theta = {k: jnp.asarray(v) for k, v in values.items()}
    measured: dict[str, list] = {}
    predicted: dict[str, list] = {}
    for p, (spins, dot, force) in zip(prepared, _segment_predictions(theta, vehicle, prepared, dt)):
        s = p.segment
        dot, force = data.lowpass(dot, dt), data.lowpass(force, dt)
        pairs = {
            f"angular_acceleration_{a}": (p.omega_dot[:, i], dot[:, i]) for i, a in enumerate("xyz")
        }
        pairs |= {
            f"specific_force_{a}": (p.accel_f[:, i], force[:, i]) for i, a in enumerate("xyz")
        }
        if s.rpm is not None:
            pairs |= {
                f"rotor_speed_{i + 1}": (s.rpm[:, i], np.asarray(spins)[:, i])
                for i in range(s.rpm.shape[1])
            }
        for k, (m, q) in pairs.items():
            measured.setdefault(k, []).append(m[p.held])
            predicted.setdefault(k, []).append(q[p.held])
    oe = {k: _score(np.concatenate(measured[k]), np.concatenate(predicted[k])) for k in measured}
    anchor = {k: _score(*ee.held_pred[k]) for k in ee.held_pred}
    held_w = data.windows(prepared, True, dt)
    r = compiled.residuals_at(theta, held_w)
    change = held_w.gyro - held_w.gyro[:, :1]
    for i, a in enumerate("xyz"):
        m = change[..., i].ravel()
        oe[f"gyro_change_{a}"] = _score(m, m + r[..., i].ravel())
    series = {k: (np.concatenate(measured[k]), np.concatenate(predicted[k])) for k in measured}
    return {"equation error": anchor, "output error": oe}, series
