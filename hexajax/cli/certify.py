"""``hexajax certify``: fly gains over an uncertainty envelope and give the verdict
(tuning/certify.py): exit status 0 certified, 1 not, 2 bad input. Its options are declared in
tuning/certify_options.py, read from ``[certify]`` of ``--config`` and the command line."""

from __future__ import annotations

import dataclasses
import functools
import sys
from pathlib import Path

from hexajax import interrupt, rundir
from hexajax.cli import common
from hexajax.errors import ConfigError
from tuning.certify_options import Options


def add_arguments(p) -> None:
    p.add_argument("--gains", help="gains.json to certify (default: the paper's gains)")
    common.add_controller(p, "default: the gains file's, else tdc")
    common.add_sensors(p, "replaces the envelope's presets; default typical and harsh")
    p.add_argument(
        "--envelope",
        help="TOML file with an [envelope] table (tuning/envelope.py; "
        "default: the documented default envelope)",
    )
    p.add_argument(
        "--config",
        help="TOML file with a [vehicle] table (default: the Firefly) and an optional [certify] "
        "table of the options below",
    )
    p.add_argument(
        "--params",
        help="PX4 .params file or airframe script: certify these px4 gains (docs/px4.md)",
    )
    common.add_declared(p, Options)
    common.add_output(p, "certify")


def read(args):
    """(vehicle, Options) of ``--config`` and the command line."""
    from hexajax.config import read_vehicle
    from hexajax.schema import check_keys, read_table

    doc = common.load(args.config) if args.config else {}
    check_keys(doc, {"vehicle", "certify"}, f"--config: {args.config}")
    table = read_table(doc, "certify", f"--config: {args.config}: ")
    opts = common.options(args, Options, table, f"--config: {args.config}: certify.")
    return read_vehicle(doc), opts


def controller_spec(args):
    """The controller spec certified, parsed once: ``--controller``, else px4 for ``--params``,
    else the gains file's, else tdc; and the option or file that named it."""
    from hexajax.control.features import Spec
    from hexajax.userfiles import load_json

    spec, where = args.controller, "--controller"
    if spec is None and args.params:
        spec = "px4"
    if spec is None and args.gains:
        data = load_json(args.gains, "--gains")
        key = "spec" if "spec" in data else "controller"
        spec = data.get(key)
        where = f"--gains: {args.gains}: {key}"  # the file named it, not the user's option
    return Spec.read(spec or "tdc", where)


def run(args) -> int:
    import jax

    from hexajax import gains_file, handling
    from hexajax.control import make
    from hexajax.ensemble import Flight
    from hexajax.schema import whole_steps
    from hexajax.sensors import Sensors, with_values
    from hexajax.validity import check_flight
    from tuning import adversary, certificate_files, certify, envelope

    vehicle, opts = read(args)
    spec = controller_spec(args)
    controller = make(str(spec), vehicle=vehicle)
    if args.params:
        if args.gains:
            raise ConfigError("--params: give either --params or --gains")
        if spec.kind != "px4":
            raise ConfigError(
                f"--params: a PX4 parameter file flies the px4 controller, not {spec}"
            )
        from hexajax.px4.params import read as read_params

        controller = dataclasses.replace(read_params(args.params), features=spec.features)
    dt_name = "--dt" if args.dt is not None or not args.config else "certify.dt"
    whole_steps(opts.duration, opts.dt, named(args, "duration"), dt_name)
    flight = Flight(duration=opts.duration, dt=opts.dt, manoeuvre=opts.manoeuvre)
    sensor_gains = {}
    if args.gains:
        controller = gains_file.read(args.gains, controller, "--gains", vehicle=vehicle, dt=opts.dt)
        sensor_gains = gains_file.sensor_gains(args.gains, dt=opts.dt)  # flown as tuned
    table = common.envelope_file(args) or {}
    spec_env = envelope.read(table, flight.duration, vehicle.n_rotors, flight.fault_spacing)
    env = spec_env.envelope
    envelope.check_controllable(env, vehicle)
    if args.sensors:
        env = dataclasses.replace(env, sensors=(args.sensors,))
    flown = {n: with_values(Sensors.preset(n), sensor_gains) for n in env.sensors}  # as tuned
    where = "the tuned gyro_cutoff_hz" if "gyro_cutoff_hz" in sensor_gains else "its gyro_cutoff_hz"
    try:
        check_flight(
            vehicle,
            flight.dt,
            {f"envelope.sensors: {n} ({where})": s for n, s in flown.items()},
            "--",
            controllers=[controller],
            source=f"--params: {args.params}: " if args.params else "px4.",
        )
    except ConfigError as e:
        if args.params and not args.config and "the vehicle" in str(e):
            raise ConfigError(
                f"{e}; no --config was given, so the vehicle is the default one: "
                "give yours (the Typhoon: --config examples/typhoon.toml)"
            ) from None
        raise
    thresholds = certify.Thresholds(
        pass_rate=opts.pass_rate, max_crashes=opts.max_crashes, rms_deg=opts.rms_deg
    )
    check_memory(args, opts)
    digests = common.input_digests(args)  # what is certified: the files as read (all checked)
    inputs = common.inputs(args)
    out = rundir.check_out(common.out_dir(args, "certify"), force=args.force, inputs=inputs)
    common.warn_latency("certify", [(str(spec), controller)], vehicle, env.sensors)
    corners = spec_env.with_corners("certify")
    total = opts.members + (len(envelope.corners(env)) if corners else 0)
    with rundir.staged(out, force=args.force, command="certify", inputs=inputs) as tmp:
        common.announce(
            args,
            f"hexajax certify: {spec} over {total} envelope members ({opts.members} "
            f"drawn{' + corners' if corners else ', no corners'}), "
            f"{flight.duration:g} s flights, manoeuvre "
            f"{flight.manoeuvre} (compiling...)",
        )
        from tqdm.auto import tqdm

        bar = tqdm(
            total=total, desc="certify", unit="member", disable=args.no_progress, dynamic_ncols=True
        )

        def progress(done, _total):
            interrupt.check()
            bar.update(done - bar.n)
            if done == _total and opts.adversarial_starts:
                print(
                    f"hexajax certify: adversarial search, {opts.adversarial_starts} starts × "
                    f"{opts.adversarial_steps} gradient steps (compiling...)",
                    file=sys.stderr,
                    flush=True,
                )

        try:
            budget = adversary.Budget(starts=opts.adversarial_starts, steps=opts.adversarial_steps)
            cert = certify.certify(
                controller,
                vehicle,
                env,
                n=opts.members,
                seed=opts.seed,
                flight=flight,
                thresholds=thresholds,
                fdi=spec.features.fdi,
                progress=progress,
                adversarial=budget,
                adjust=functools.partial(gains_file.with_sensor_gains, gains=sensor_gains),
                corners=corners,
            )
        finally:
            bar.close()
        # Handling on the envelope's first sensor preset: what a pilot of these gains feels.
        quality = handling.fly(
            vehicle,
            controller,
            sensors=flown[env.sensors[0]],
            dt=flight.dt,
            key=jax.random.PRNGKey(opts.seed),
        )
        source = args.gains or args.params
        title = f"{spec} gains of {source}" if source else f"the default {spec} gains"
        certificate_files.write(
            cert,
            tmp,
            title=title,
            flight=flight,
            vehicle=vehicle,
            controller=controller,
            seed=opts.seed,
            spec=str(spec),
            env=env,
            sensor_gains=sensor_gains,
            gains=str(Path(args.gains).resolve()) if args.gains else None,
            px4_source={"params": str(Path(args.params).resolve())} if args.params else None,
            inputs=digests,
            handling=handling.labelled(quality, env.sensors[0]),
        )
        interrupt.check()
    print(cert.line())
    print(f"wrote {out}/ (REPORT.md, certificate.json, members.csv, worst_cases/)")
    return 0 if cert.certified else 1


def named(args, field: str) -> str:
    """An option as a message names it: its flag where the command line gave it (or there is no
    --config), else its key in the [certify] table of --config."""
    if getattr(args, field) is not None or not args.config:
        return f"--{field.replace('_', '-')}"
    return f"--config: {args.config}: certify.{field}"


def check_memory(args, opts) -> None:
    """Refuse, before compiling, a certification whose compiled calls would not fit: the member
    flights (metrics only) and the adversarial search's gradients, chunk by chunk."""
    from hexajax import memory
    from tuning import adversary, certify
    from tuning.config import EVAL_BYTES, gradient_bytes

    steps = round(opts.duration / opts.dt)
    memory.require(
        certify.chunk_size() * EVAL_BYTES,
        f"flights of {certify.chunk_size()} members × {steps:,} steps",
        named(args, "members"),
    )
    if opts.adversarial_starts:
        chunk = adversary.chunk_size(opts.adversarial_starts)
        memory.require(
            chunk * gradient_bytes(steps),
            f"the adversarial gradients of {chunk} "
            f"starts × {steps:,} steps (use a larger dt or a shorter duration)",
            named(args, "adversarial_starts"),
        )
