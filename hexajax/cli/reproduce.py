"""``hexajax reproduce``: the paper's §4 example, TDC against PID, with and without wind, each
claim of the paper checked (hexajax/reproduce.py)."""

from __future__ import annotations

from hexajax import rundir
from hexajax.cli import common


def add_arguments(p) -> None:
    p.add_argument("--config", help="TOML file with a [vehicle] table (default: the Firefly)")
    p.add_argument("--duration", type=float, default=50.0, help="flight length [s] (default 50)")
    p.add_argument("--gains", help="gains.json of `hexajax tune`: fly its tuned TDC gains")
    common.add_sensors(p, "default ideal, as in the paper")
    common.add_output(p, "reproduce", progress=False)


def run(args) -> int:
    from hexajax import gains_file
    from hexajax.config import build, vehicle_table
    from hexajax.control import TDC
    from hexajax.reproduce import reproduce, verdict

    vehicle = common.config_vehicle(args)
    # simulate's rules on the paper flight of this vehicle: whole steps, motor lag, gyro cutoff
    cfg = build({"vehicle": vehicle_table(vehicle)}, duration=args.duration, sensors=args.sensors)
    out = common.out_dir(args, "reproduce")
    rundir.check_out(out, force=args.force, inputs=common.inputs(args))
    tdc, sensor_gains = None, {}
    if args.gains:  # its tuned sensor gains fly too, as in simulate and certify
        dt = cfg.scenario.dt
        tdc = gains_file.read(args.gains, TDC.paper(vehicle), "--gains", vehicle=vehicle, dt=dt)
        sensor_gains = gains_file.sensor_gains(args.gains, dt=dt)
    common.announce(args, f"hexajax reproduce: 4 flights of {args.duration:g} s (compiling...)")
    rows = reproduce(
        out,
        args.duration,
        force=args.force,
        tdc=tdc,
        gains_source=args.gains,
        vehicle=vehicle,
        inputs=common.inputs(args),
        sensors=args.sensors or "ideal",
        sensor_gains=sensor_gains,
    )
    for row in rows:
        print(f"[{verdict(row['held'])}] {row['claim']}")
    print(f"wrote {out}/ (REPORT.md, metrics.json, figures)")
    return 0
