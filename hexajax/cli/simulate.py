"""``hexajax simulate``: fly one scenario (default: the paper's §4 flight) and write its
trajectory table, metrics and figures."""

from __future__ import annotations

import dataclasses
import sys
import time

from hexajax import interrupt, rundir
from hexajax.cli import common
from hexajax.errors import ConfigError

SAMPLE_BYTES = 45 * 8  # one recorded step in the scan (every step, before decimation)
ROW_BYTES = 60 * 8 * 4  # one table row: the frame, its CSV text and the copies on the way


def add_arguments(p) -> None:
    p.add_argument("--config", help="TOML file (see examples/); default: the paper scenario")
    common.add_controller(p, "overrides the config's")
    p.add_argument("--duration", type=float, help="flight length [s] (default 50)")
    p.add_argument("--format", choices=("csv", "parquet"), default="csv", help="trajectory table")
    p.add_argument(
        "--gains",
        help="gains.json of `hexajax tune`: fly its tuned gains (of the same --controller)",
    )
    common.add_sensors(p, "default: the config's, else ideal")
    common.add_output(p, "simulate", progress=False)


def run(args) -> int:
    import jax

    from hexajax import io, plotting
    from hexajax.analysis import thrust_margins, thrust_warning
    from hexajax.config import build, vehicle_table
    from hexajax.control.stability import latency_warning
    from hexajax.gains_file import gains_table
    from hexajax.reproduce import WINDOW_NAMES
    from hexajax.rollout import simulate
    from hexajax.sensors import sensors_table

    raw = common.load(args.config) if args.config else {}
    cfg = build(raw, args.controller, args.duration, args.sensors)
    check_trajectory_size(cfg)
    if args.gains:
        cfg = with_gains(cfg, args.gains)
    out = common.out_dir(args, "simulate")
    suffix = ".parquet" if args.format == "parquet" else ".csv"
    if args.format == "parquet":
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise ConfigError(
                "--format: parquet needs pyarrow (pip install 'hexajax[parquet]')"
            ) from None
    inputs = common.inputs(args)
    rundir.check_out(out, force=args.force, inputs=inputs)  # before any warning
    margins = thrust_margins(cfg.vehicle, cfg.scenario.faults, cfg.scenario.duration)
    if warning := thrust_warning(margins):
        print(f"hexajax simulate: {warning}", file=sys.stderr)
    if warning := latency_warning(cfg.controller, cfg.vehicle, cfg.scenario.sensors):
        print(f"hexajax simulate: {warning}", file=sys.stderr)
    name = common.label(cfg.controller)
    with rundir.staged(out, force=args.force, command="simulate", inputs=inputs) as tmp:
        start = time.perf_counter()
        what = f"{name}, {cfg.scenario.duration:g} s flight, dt = {cfg.scenario.dt:g} s"
        common.announce(args, f"hexajax simulate: {what} (compiling...)")
        traj = simulate(
            cfg.vehicle,
            cfg.controller,
            cfg.scenario,
            cfg.key(),
            integrator=cfg.integrator,
            decimation=cfg.decimation,
        )
        jax.block_until_ready(traj)
        interrupt.check()
        wall = time.perf_counter() - start
        n_windows = len(cfg.scenario.window_edges) - 1
        names = WINDOW_NAMES if n_windows == len(WINDOW_NAMES) else None
        assert traj.metrics is not None  # simulate records them
        metrics = io.metrics_dict(traj.metrics, names)
        metrics["controller"] = name
        metrics["wall_s"] = round(wall, 3)
        metrics["vehicle"] = vehicle_table(cfg.vehicle)
        metrics |= margins
        metrics["sensors"] = sensors_table(cfg.scenario.sensors)
        # what was flown (a gains file may name only some)
        metrics["gains"] = gains_table(cfg.controller.gains)
        io.write_table(io.trajectory_frame(traj), tmp / f"trajectory{suffix}")
        io.write_json(metrics, tmp / "metrics.json")
        onsets = plotting.flight_events(cfg.scenario.faults, cfg.scenario.duration, traj.metrics)
        title = plotting.flight_title(
            name, metrics["sensors"]["preset"], margins["thrust_to_weight"], traj.metrics
        )
        duration = cfg.scenario.duration
        plotting.save(plotting.time_history(traj, onsets, title), tmp / "time_history.png")
        plotting.save(
            plotting.rotor_speeds(traj, onsets, title, cfg.scenario.faults, duration),
            tmp / "rotor_speeds.png",
        )
        plotting.save(plotting.wind_components(traj, title, onsets), tmp / "wind.png")
        interrupt.check()  # before the outputs are committed
    status = (
        f"crashed ({metrics['crash_reason']}) at {metrics['crash_time_s']:.2f} s"
        if metrics["crashed"]
        else "no crash"
    )
    rms = metrics["overall"]
    print(
        f"{status}; roll RMS {rms['roll_rms_deg']:.2f} deg, pitch RMS {rms['pitch_rms_deg']:.2f} "
        f"deg over the flight; wrote {out}/ in {wall:.1f} s"
    )
    return 0


def check_trajectory_size(cfg) -> None:
    """Refuse, before compiling, a flight whose recorded trajectory would not fit in memory."""
    from hexajax import memory

    steps = cfg.scenario.n_steps
    need = steps * SAMPLE_BYTES + (steps // cfg.decimation) * ROW_BYTES
    memory.require(
        need,
        f"the trajectory of {steps:,} steps (use a larger dt or decimation)",
        "duration",
        have=memory.host(),
    )


def with_gains(cfg, path):
    """The config with its controller's gains replaced by those of a gains.json (of the same
    controller: a pid file needs --controller pid), and its tuned sensor gains flown, as
    certify flies them."""
    from hexajax import gains_file

    dt = cfg.scenario.dt
    controller = gains_file.read(path, cfg.controller, "--gains", vehicle=cfg.vehicle, dt=dt)
    scenario = gains_file.with_sensor_gains(cfg.scenario, gains_file.sensor_gains(path, dt=dt))
    return dataclasses.replace(cfg, controller=controller, scenario=scenario)
