"""Command-line interface: ``hexajax tune``, ``sweep``, ``simulate``, ``reproduce``,
``certify``, ``acai``.

Bad input gets one line on stderr naming the field and the allowed values, exit status 2.
"""

from __future__ import annotations

# The signal handlers went in with the hexajax package (hexajax/__init__.py), before numpy.
import argparse
import dataclasses
import datetime as _dt
import functools
import os
import sys
import time
import warnings
from pathlib import Path

# Only light modules here: the console script installs its signal handlers before jax loads.
from hexajax import compile_cache, interrupt, notices, rundir
from hexajax.errors import ConfigError
from hexajax.userfiles import load_config as load

WINDOW_NAMES = ("nominal", "after_fault_1", "after_fault_2", "after_fault_3")


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit status 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def _out(args, command: str) -> Path:
    """``--out`` (an empty one is refused by rundir.check_out), default runs/COMMAND-<time>."""
    if args.out is not None:
        return Path(args.out) if args.out.strip() else args.out
    return Path("runs") / f"{command}-{_dt.datetime.now():%Y%m%d-%H%M%S}"


def _inputs(args) -> list:
    """The files a run reads, which --force must never delete."""
    names = ("config", "gains", "batch", "envelope", "params")
    logs = [text.split("@")[0] for text in getattr(args, "logs", None) or ()]
    return [getattr(args, name, None) for name in names] + logs


def _simulate(args) -> int:
    import jax

    from hexajax import io, plotting
    from hexajax.analysis import thrust_margins, thrust_warning
    from hexajax.config import build, vehicle_table
    from hexajax.control.stability import latency_warning
    from hexajax.gains_file import gains_table
    from hexajax.rollout import simulate
    from hexajax.sensors import sensors_table

    cfg = build(
        load(args.config) if args.config else {}, args.controller, args.duration, args.sensors
    )
    _check_trajectory_size(cfg)
    if args.gains:
        cfg = _with_gains(cfg, args.gains)
    out = _out(args, "simulate")
    suffix = ".parquet" if args.format == "parquet" else ".csv"
    if args.format == "parquet":
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise ConfigError(
                "--format: parquet needs pyarrow (pip install 'hexajax[parquet]')"
            ) from None
    rundir.check_out(out, force=args.force, inputs=_inputs(args))  # before any warning
    margins = thrust_margins(cfg.vehicle, cfg.scenario.faults, cfg.scenario.duration)
    if warning := thrust_warning(margins):
        print(f"hexajax simulate: {warning}", file=sys.stderr)
    if warning := latency_warning(cfg.controller, cfg.vehicle, cfg.scenario.sensors):
        print(f"hexajax simulate: {warning}", file=sys.stderr)
    with rundir.staged(out, force=args.force, command="simulate", inputs=_inputs(args)) as tmp:
        start = time.perf_counter()
        what = (
            f"{_label(cfg.controller)}, {cfg.scenario.duration:g} s flight, "
            f"dt = {cfg.scenario.dt:g} s"
        )
        _announce(args, f"hexajax simulate: {what} (compiling...)")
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
        metrics = io.metrics_dict(traj.metrics, names)
        metrics["controller"] = _label(cfg.controller)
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
            _label(cfg.controller),
            metrics["sensors"]["preset"],
            margins["thrust_to_weight"],
            traj.metrics,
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


SAMPLE_BYTES = 45 * 8  # one recorded step in the scan (every step, before decimation)
ROW_BYTES = 60 * 8 * 4  # one table row: the frame, its CSV text and the copies on the way


def _check_trajectory_size(cfg) -> None:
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


def _with_gains(cfg, path):
    """The config with its controller's gains replaced by those of a gains.json (of the same
    controller: a pid file needs --controller pid), and its tuned sensor gains flown, as
    certify flies them."""
    from hexajax import gains_file

    dt = cfg.scenario.dt
    controller = gains_file.read(path, cfg.controller, "--gains", vehicle=cfg.vehicle, dt=dt)
    scenario = gains_file.with_sensor_gains(cfg.scenario, gains_file.sensor_gains(path, dt=dt))
    return dataclasses.replace(cfg, controller=controller, scenario=scenario)


def _reproduce(args) -> int:
    from hexajax import gains_file
    from hexajax.config import build, vehicle_table
    from hexajax.control import TDC
    from hexajax.reproduce import reproduce, verdict

    vehicle = _config_vehicle(args)
    # simulate's rules on the paper flight of this vehicle: whole steps, motor lag, gyro cutoff
    cfg = build({"vehicle": vehicle_table(vehicle)}, duration=args.duration, sensors=args.sensors)
    out = _out(args, "reproduce")
    rundir.check_out(out, force=args.force, inputs=_inputs(args))
    tdc, sensor_gains = None, {}
    if args.gains:  # its tuned sensor gains fly too, as in simulate and certify
        dt = cfg.scenario.dt
        tdc = gains_file.read(args.gains, TDC.paper(vehicle), "--gains", vehicle=vehicle, dt=dt)
        sensor_gains = gains_file.sensor_gains(args.gains, dt=dt)
    _announce(args, f"hexajax reproduce: 4 flights of {args.duration:g} s (compiling...)")
    rows = reproduce(
        out,
        args.duration,
        force=args.force,
        tdc=tdc,
        gains_source=args.gains,
        vehicle=vehicle,
        inputs=_inputs(args),
        sensors=args.sensors or "ideal",
        sensor_gains=sensor_gains,
    )
    for row in rows:
        print(f"[{verdict(row['held'])}] {row['claim']}")
    print(f"wrote {out}/ (REPORT.md, metrics.json, figures)")
    return 0


def _warn_latency(command: str, controllers, vehicle, presets) -> None:
    """One stderr line per controller whose TDC loop diverges with some of the sensor presets
    it will fly (hexajax.control.stability.latency_warning)."""
    from hexajax.control.stability import latency_warning
    from hexajax.sensors import Sensors

    for name, controller in controllers:
        lines = {
            p: latency_warning(controller, vehicle, Sensors.preset(p))
            for p in presets
            if p != "ideal"
        }
        flagged = [p for p, line in lines.items() if line]
        if flagged:  # the last preset's edge is the lowest (presets run ideal → harsh)
            print(
                f"hexajax {command}: {name} with {'/'.join(flagged)} sensors: {lines[flagged[-1]]}",
                file=sys.stderr,
            )


def _certify(args) -> int:
    """Certify gains over an envelope (tuning/certify.py): exit 0 certified, 1 not, 2 bad
    input."""
    import jax

    from hexajax import gains_file, handling
    from hexajax.control import make
    from hexajax.control.features import canonical, check_spec
    from hexajax.ensemble import Flight
    from hexajax.sensors import Sensors, with_values
    from hexajax.userfiles import load_json
    from hexajax.validity import check_flight
    from tuning import adversary, certify, envelope

    _check_seed(args.seed)
    vehicle = _config_vehicle(args)
    spec, where = args.controller, "--controller"
    if spec is None and args.params:
        spec = "px4"
    if spec is None and args.gains:
        data = load_json(args.gains, "--gains")
        key = "spec" if "spec" in data else "controller"
        spec = data.get(key)
        where = f"--gains: {args.gains}: {key}"  # the file named it, not the user's option
    spec = canonical(*check_spec(spec or "tdc", where))  # reports name one spelling
    controller = make(spec, vehicle=vehicle)
    if args.params:
        if args.gains:
            raise ConfigError("--params: give either --params or --gains")
        if controller.kind != "px4":
            raise ConfigError(
                f"--params: a PX4 parameter file flies the px4 controller, not {spec}"
            )
        from hexajax.px4.params import read as read_params

        controller = dataclasses.replace(read_params(args.params), features=controller.features)
    if not 1e-4 <= args.dt <= 0.05:
        raise ConfigError(f"--dt: must be >= 0.0001 and <= 0.05 s, got {args.dt!r}")
    steps = args.duration / args.dt
    if not 2.0 <= args.duration <= 120.0 or abs(steps - round(steps)) > 1e-6:
        raise ConfigError(
            f"--duration: must be from 2 to 120 s in whole steps of --dt "
            f"{args.dt:g} s, got {args.duration!r}"
        )
    flight = Flight(duration=args.duration, dt=args.dt, manoeuvre=args.manoeuvre)
    sensor_gains = {}
    if args.gains:
        controller = gains_file.read(args.gains, controller, "--gains", vehicle=vehicle, dt=args.dt)
        sensor_gains = gains_file.sensor_gains(args.gains, dt=args.dt)  # flown as tuned
    table = _envelope_file(args) or {}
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
        pass_rate=args.pass_rate, max_crashes=args.max_crashes, rms_deg=args.rms_deg
    )
    for name, value, lo, hi in (
        ("--pass-rate", args.pass_rate, 0.0, 1.0),
        ("--rms-deg", args.rms_deg, 1e-3, 90.0),
    ):
        if not lo <= value <= hi:
            raise ConfigError(f"{name}: must be from {lo:g} to {hi:g}, got {value!r}")
    if args.max_crashes < 0:
        raise ConfigError(f"--max-crashes: must be >= 0, got {args.max_crashes}")
    if not 0 <= args.adversarial_starts <= 4096 or not 1 <= args.adversarial_steps <= 1000:
        raise ConfigError(
            f"--adversarial-starts: must be from 0 to 4096 (and --adversarial-steps "
            f"from 1 to 1000), got {args.adversarial_starts} and "
            f"{args.adversarial_steps}"
        )
    if not 1 <= args.members <= certify.MAX_MEMBERS:
        raise ConfigError(f"--members: must be from 1 to {certify.MAX_MEMBERS}, got {args.members}")
    _check_certify_memory(args)
    digests = _input_digests(args)  # what is certified: the files as read (all checked by now)
    out = rundir.check_out(_out(args, "certify"), force=args.force, inputs=_inputs(args))
    _warn_latency("certify", [(spec, controller)], vehicle, env.sensors)
    corners = spec_env.with_corners("certify")
    total = args.members + (len(envelope.corners(env)) if corners else 0)
    with rundir.staged(out, force=args.force, command="certify", inputs=_inputs(args)) as tmp:
        _announce(
            args,
            f"hexajax certify: {spec} over {total} envelope members ({args.members} "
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
            if done == _total and args.adversarial_starts:
                print(
                    f"hexajax certify: adversarial search, {args.adversarial_starts} starts × "
                    f"{args.adversarial_steps} gradient steps (compiling...)",
                    file=sys.stderr,
                    flush=True,
                )

        try:
            budget = adversary.Budget(starts=args.adversarial_starts, steps=args.adversarial_steps)
            cert = certify.certify(
                controller,
                vehicle,
                env,
                n=args.members,
                seed=args.seed or 0,
                flight=flight,
                thresholds=thresholds,
                fdi="+fdi" in spec,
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
            key=jax.random.PRNGKey(args.seed or 0),
        )
        source = args.gains or args.params
        title = f"{spec} gains of {source}" if source else f"the default {spec} gains"
        certify.write(
            cert,
            tmp,
            title=title,
            flight=flight,
            vehicle=vehicle,
            controller=controller,
            seed=args.seed or 0,
            spec=spec,
            env=env,
            sensor_gains=sensor_gains,
            gains=str(Path(args.gains).resolve()) if args.gains else None,
            px4_source={"params": str(Path(args.params).resolve())} if args.params else None,
            inputs=digests,
            handling=dict(quality, sensors=env.sensors[0]),
        )
        interrupt.check()
    print(cert.line())
    print(f"wrote {out}/ (REPORT.md, certificate.json, members.csv, worst_cases/)")
    return 0 if cert.certified else 1


def _input_digests(args) -> dict:
    """{file: SHA-256} of every file the command read (its identity in what it writes)."""
    from hexajax.userfiles import sha256

    return {str(Path(p).resolve()): sha256(p, p) for p in _inputs(args) if p}


def _check_certify_memory(args) -> None:
    """Refuse, before compiling, a certification whose compiled calls would not fit: the member
    flights (metrics only) and the adversarial search's gradients, chunk by chunk."""
    from hexajax import memory
    from tuning import adversary, certify
    from tuning.config import EVAL_BYTES, gradient_bytes

    steps = round(args.duration / args.dt)
    memory.require(
        certify.chunk_size() * EVAL_BYTES,
        f"flights of {certify.chunk_size()} members × {steps:,} steps",
        "--members",
    )
    if args.adversarial_starts:
        chunk = adversary.chunk_size(args.adversarial_starts)
        memory.require(
            chunk * gradient_bytes(steps),
            f"the adversarial gradients of {chunk} "
            f"starts × {steps:,} steps (use a larger --dt or a shorter --duration)",
            "--adversarial-starts",
        )


def _interrupted(e, out) -> int:
    """Where an interrupted tune stands and how to continue it; the exit status."""
    done = "the search is complete; " if e.search_done else ""
    print(
        f"hexajax tune: interrupted; {done}checkpoint saved in {e}; continue with "
        f"`hexajax tune --out {out} --resume`",
        file=sys.stderr,
    )
    return 128 + e.signum


def _tune_batch(args, cfg, path, out) -> int:
    from tuning import batch, variants
    from tuning.run import TuneInterrupted, prepare_output

    if args.resume and not Path(path).is_file():
        raise ConfigError(f"--resume: {path} is missing")
    rows, vehicles = variants.read(path, cfg.raw.get("vehicle"))
    cfgs = batch.configs(cfg, vehicles, list(rows["name"]))  # valid before --out is touched
    prepare_output(out, args.resume, args.force, create=False, inputs=_inputs(args))

    def announce():
        _announce(
            args,
            f"hexajax tune --batch: {len(rows)} variants, controller {cfg.kind}, "
            f"preset {cfg.preset}, {cfg.splits['train'].size} training members each, "
            f"{cfg.flight.duration:g} s flights (compiling...)",
        )

    try:
        summary = batch.tune_batch(
            cfg,
            rows,
            vehicles,
            out,
            resume=args.resume,
            force=args.force,
            progress=not args.no_progress,
            announce=announce,
            cfgs=cfgs,
        )
    except TuneInterrupted as e:
        return _interrupted(e, out)
    t = summary["test_cost"]
    print(
        f"{summary['variants']} variants: mean test cost {t['start']:.2f} -> {t['tuned']:.2f} "
        f"deg^2 s; {summary['iterations']} steps in {summary['wall_s']:.0f} s; wrote {out}/ "
        "(gains.parquet, gains/, REPORT.md)"
    )
    return 0


def _announce(args, line: str) -> None:
    """The input is checked and compiling starts: the held notices (hexajax.notices), then
    ``line``."""
    args.notices.release()
    print(line, file=sys.stderr, flush=True)


def _label(controller) -> str:
    """The controller as a spec names it: its form and features (e.g. "indi+fdi")."""
    from hexajax.control.loop import features_of
    from hexajax.gains_file import form_of

    return form_of(controller) + features_of(controller).suffix


def _list_gains(kind: str) -> int:
    from hexajax.control.features import check_spec
    from hexajax.gains_file import paper_controller
    from tuning.params import catalogue

    check_spec(kind, "--controller")
    print(
        f"tunable gains of the {kind} controller (free = [...] in a tune config; bounds per "
        "unit model inertia where marked):"
    )
    for name, r in catalogue(paper_controller(kind)).items():
        per = " × inertia" if r.per_inertia else ""
        print(f"  {name:28s} [{r.lo:g}, {r.hi:g}]{per} {r.unit}  {r.why}")
    return 0


def _envelope_file(args) -> dict | None:
    """The [envelope] table of ``--envelope FILE`` (tune, certify), None without one."""
    from hexajax.schema import check_keys, read_table

    if not args.envelope:
        return None
    doc = load(args.envelope, "--envelope")
    check_keys(doc, {"envelope"}, f"--envelope: {args.envelope}")
    return read_table(doc, "envelope", f"--envelope: {args.envelope}: ")


def _tune(args) -> int:
    from hexajax.userfiles import load_json
    from tuning import config as tune_config
    from tuning.run import TuneInterrupted, prepare_output, tune

    if args.list_gains:
        raw = load(args.config) if args.config else {}
        return _list_gains(args.controller or tune_config.build(raw).kind)
    if args.resume:
        if not args.out:
            raise ConfigError("--resume: name the run to continue with --out DIR")
        given = [
            f"--{n}"
            for n in (
                "preset",
                "config",
                "envelope",
                "method",
                "seed",
                "sensors",
                "controller",
                "batch",
            )
            if getattr(args, n)
        ]
        if given:
            raise ConfigError(
                f"--resume: the run's own config.json is used; drop {', '.join(given)}"
            )
        if args.force:
            raise ConfigError("--resume: cannot be combined with --force")
        rundir.check_out(args.out, resume=True)
        path = Path(args.out) / "config.json"
        raw = load_json(path, "--resume")
        try:
            cfg = tune_config.build(raw)
        except ConfigError as e:
            raise ConfigError(f"--resume: {path} is not a valid tune config ({e})") from None
    else:
        _check_seed(args.seed)
        raw = load(args.config) if args.config else {}
        envelope = _envelope_file(args)
        if envelope is not None:
            if "envelope" in raw:
                raise ConfigError(
                    f"--envelope: {args.config} has its own [envelope]; give one of the two"
                )
            raw = raw | {"envelope": envelope}
        cfg = tune_config.build(
            raw,
            args.preset,
            args.method,
            args.seed,
            sensors=args.sensors,
            controller=args.controller,
        )
    out = _out(args, "tune")
    kept = Path(out) / "batch.json"  # a batch job's variants, for --resume
    batch = (
        args.batch
        if args.batch is not None
        else (str(kept) if args.resume and kept.is_file() else None)
    )
    if batch == "":
        raise ConfigError("--batch: name a CSV, TOML or JSON file of vehicle variants")
    if batch is not None:
        return _tune_batch(args, cfg, batch, out)
    prepare_output(out, args.resume, args.force, create=False, inputs=_inputs(args))
    sizes = ", ".join(f"{s} {spec.size}" for s, spec in cfg.splits.items())
    what = (
        f"preset {cfg.preset}, controller {cfg.kind}, method {cfg.method}, "
        f"{len(cfg.free)} free gains, members {sizes}"
    )

    def announce():
        _announce(args, f"hexajax tune: {what}, {cfg.flight.duration:g} s flights (compiling...)")

    try:
        summary = tune(
            cfg,
            out,
            resume=args.resume,
            force=args.force,
            progress=not args.no_progress,
            announce=announce,
        )
    except TuneInterrupted as e:
        return _interrupted(e, out)
    b, t = summary["baseline"], summary["tuned"]
    print(
        f"test cost {b['test_cost']:.2f} -> {t['test_cost']:.2f} deg^2 s "
        f"(x{t['test_cost'] / b['test_cost']:.3f}); validation {b['val_cost']:.2f} -> "
        f"{t['val_cost']:.2f}; {summary['rollouts']} rollouts in "
        f"{summary['wall_s']:.0f} s; wrote {out}/ (gains.json, REPORT.md)"
    )
    verdict, cert = summary["verdict"], summary["certificate"]
    rate = "—" if cert["pass_rate"] is None else f"{cert['pass_rate']:.1%}"
    print(
        f"certificate: {rate} of {cert['controllable_members']} controllable "
        f"envelope members pass, {cert['crashes']} crash ({out}/certificate/)"
    )
    for line in verdict["lines"]:
        print(f"WARNING: {line}")
    print(
        "verdict: "
        + (
            "OK: better than the start, no new crashes, certified"
            if verdict["ok"]
            else "NOT OK (see the warnings above and REPORT.md)"
        )
    )
    return 0


def _sweep(args) -> int:
    from hexajax.sweep import config as sweep_config
    from hexajax.sweep import runner, sweep

    if args.resume and not args.out:
        raise ConfigError("--resume: name the sweep to continue with --out DIR")
    if args.resume and args.force:
        raise ConfigError("--resume: cannot be combined with --force")
    out = _out(args, "sweep")
    saved = None
    if args.resume:  # the sweep's own config, as tune --resume uses its config.json
        rundir.check_out(out, resume=True)
        saved = runner.read_manifest(out).get("config")
        given = [f"--{n}" for n in ("preset", "config", "sensors") if getattr(args, n)]
        if saved is not None and given:
            raise ConfigError(
                f"--resume: the sweep's own config (in {out}/{runner.MANIFEST}) "
                f"is used; drop {', '.join(given)}"
            )
    if saved is not None:
        try:
            cfg = sweep_config.build(saved["raw"], base_dir=Path(saved["base_dir"]))
        except (ConfigError, KeyError, TypeError) as e:
            raise ConfigError(
                f"--resume: {out}/{runner.MANIFEST} holds no valid sweep config ({e})"
            ) from None
    else:  # a new sweep (or one whose sweep.json predates the saved config)
        raw, base = {}, Path.cwd()
        if args.config:
            raw, base = load(args.config), Path(args.config).resolve().parent
        cfg = sweep_config.build(raw, args.preset, base_dir=base, sensors=args.sensors)
    gains = [c.gains_file for c in cfg.controllers if c.gains_file]
    rundir.check_out(
        out, force=args.force, resume=args.resume, resumable=True, inputs=_inputs(args) + gains
    )
    if args.resume:
        runner.check_resumable(out, cfg)
    flown = [(c.name, runner.controller_of(c, cfg.vehicle)) for c in cfg.controllers]
    _warn_latency("sweep", flown, cfg.vehicle, cfg.sensors)
    _announce(
        args,
        f"hexajax sweep: preset {cfg.preset}, {cfg.size} flights of "
        f"{cfg.duration:g} s, controllers {', '.join(c.name for c in cfg.controllers)} "
        "(compiling...)",
    )
    try:
        info = sweep(cfg, out, resume=args.resume, force=args.force, progress=not args.no_progress)
    except runner.SweepInterrupted as e:
        print(
            f"hexajax sweep: interrupted; finished chunks are in {out}/chunks; continue with "
            f"`hexajax sweep --out {out} --resume`",
            file=sys.stderr,
        )
        return 128 + e.signum
    rates = ", ".join(f"{c} {v['success_rate']:.3f}" for c, v in info["by_controller"].items())
    print(
        f"{info['members']} flights in {info['wall_s']:.1f} s; success rate {rates}; "
        f"{info['controller_failures']} controller failures, {info['infeasible_crashes']} "
        f"crashes in infeasible cases; wrote {out}/ (results.parquet, REPORT.md)"
    )
    return 0


def _acai(args) -> int:
    import json
    import math

    from hexajax.analysis import acai_arguments, hover_acai, min_thrust_to_weight

    vehicle = _config_vehicle(args)
    if args.layout:
        from hexajax.layout import layout

        angles, signs = layout(args.layout)
        vehicle = vehicle.replace(arm_angles=angles, spin_signs=signs)
    n = vehicle.n_rotors
    text = args.health or ",".join(["1"] * n)
    try:
        health = [float(x) for x in text.split(",")]
    except ValueError:
        raise ConfigError(f"--health: expected {n} comma-separated numbers, got {text!r}") from None
    if len(health) != n or not all(0.0 <= h <= 1.0 for h in health):
        raise ConfigError(f"--health: need {n} values in [0, 1] (one per rotor), got {text!r}")
    overrides = {}
    for name in ("mass", "arm_length", "max_rotor_thrust", "moment_ratio"):
        value = getattr(args, name)
        if value is not None and not (math.isfinite(value) and 0 < value <= 1e6):
            raise ConfigError(
                f"--{name.replace('_', '-')}: must be > 0 and <= 1e6 (finite), got {value!r}"
            )
        if value is not None:
            overrides[name] = value
    kwargs = acai_arguments(vehicle) | overrides
    yaw = not args.no_yaw
    index = float(hover_acai(health=health, yaw=yaw, **kwargs))
    kwargs.pop("max_rotor_thrust")
    tw = min_thrust_to_weight(health=health, yaw=yaw, **kwargs)
    result = {
        "layout": args.layout or "config",
        "health": health,
        "yaw": yaw,
        "acai": index if math.isfinite(index) else None,
        "controllable": bool(index > 1e-9),
        "min_thrust_to_weight_for_hover": None if math.isinf(tw) else tw,
    }
    if args.json:
        print(json.dumps(result, allow_nan=False))
    else:
        axes = "T, L, M, N" if yaw else "T, L, M (yaw given up)"
        need = "none (never controllable)" if math.isinf(tw) else f"{tw:.3f}"
        verdict = "controllable" if result["controllable"] else "NOT controllable"
        print(f"ACAI ({axes}) = {index:.4f} -> {verdict}")
        print(f"minimum thrust-to-weight for hover with this health: {need}")
    return 0


def _export(args) -> int:
    from hexajax.px4.export import export

    path, count = export(args.px4, args.out, args.vehicle, args.force)
    print(
        f"hexajax export: wrote {path} ({count} PX4 parameters; load it in QGroundControl: "
        "Vehicle Setup > Parameters > Tools > Load from file)"
    )
    return 0


def _config_vehicle(args):
    """The [vehicle] of ``--config`` (a file that may hold only that table), else the default."""
    from hexajax.config import vehicle_only
    from hexajax.schema import check_keys
    from hexajax.vehicle import VehicleParams

    if not args.config:
        return VehicleParams.default()
    doc = load(args.config)
    check_keys(doc, {"vehicle"}, f"--config: {args.config}")  # this command reads nothing else
    return vehicle_only(doc)


def _cache_option(p) -> None:
    p.add_argument(
        "--no-cache",
        action="store_true",
        help="do not use the persistent compilation cache (hexajax/compile_cache.py; "
        "also HEXAJAX_NO_CACHE=1)",
    )


def _job_options(p, command: str) -> None:
    """Output options of the resumable jobs (tune, sweep)."""
    _cache_option(p)
    p.add_argument("--out", help=f"output directory (default runs/{command}-<time>)")
    p.add_argument("--resume", action="store_true", help=f"continue the {command} in --out")
    p.add_argument("--force", action="store_true", help="replace an existing --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


SENSOR_PRESETS = ("ideal", "typical", "harsh")  # hexajax.sensors.PRESET_NAMES (jax-free here)


def _sensors_option(p, what: str) -> None:
    p.add_argument(
        "--sensors",
        choices=SENSOR_PRESETS,
        help=f"sensor preset: ideal reads the true state; typical and harsh add IMU "
        f"noise, vibration, an estimator and latency ({what})",
    )


def parser() -> argparse.ArgumentParser:
    from hexajax import __version__

    p = _Parser(prog="hexajax", description="Fault-tolerant hexacopter simulation (JAX).")
    p.add_argument("--version", action="version", version=f"hexajax {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    s = sub.add_parser("simulate", help="fly one scenario (default: the paper's §4 flight)")
    s.add_argument("--config", help="TOML file (see examples/); default: the paper scenario")
    s.add_argument(
        "--controller",
        help="override the config's controller: tdc | indi | pid | px4 (indi: the INDI form of "
        "the TDC; px4: PX4's attitude/rate control and allocation, docs/px4.md), each with "
        "optional +wls +fdi +hold (e.g. tdc+fdi: fault detection and the fault-aware allocator; "
        "docs/fault_tolerance.md)",
    )
    s.add_argument("--duration", type=float, help="flight length [s] (default 50)")
    s.add_argument("--out", help="output directory (default runs/simulate-<time>)")
    s.add_argument("--format", choices=("csv", "parquet"), default="csv", help="trajectory table")
    s.add_argument("--force", action="store_true", help="overwrite an existing --out")
    s.add_argument(
        "--gains",
        help="gains.json of `hexajax tune`: fly its tuned gains (of the same --controller)",
    )
    _sensors_option(s, "default: the config's, else ideal")
    _cache_option(s)
    s.set_defaults(run=_simulate)
    r = sub.add_parser(
        "reproduce", help="the paper's §4 example: TDC vs PID, with and without wind"
    )
    r.add_argument("--config", help="TOML file with a [vehicle] table (default: the Firefly)")
    r.add_argument("--duration", type=float, default=50.0, help="flight length [s] (default 50)")
    r.add_argument("--out", help="output directory (default runs/reproduce-<time>)")
    r.add_argument("--force", action="store_true", help="overwrite an existing --out")
    r.add_argument("--gains", help="gains.json of `hexajax tune`: fly its tuned TDC gains")
    _sensors_option(r, "default ideal, as in the paper")
    _cache_option(r)
    r.set_defaults(run=_reproduce)
    t = sub.add_parser("tune", help="tune a controller's gains on a fault/wind ensemble (main job)")
    t.add_argument(
        "--preset",
        choices=("quick", "paper", "full"),
        help="ensemble and budget (default: the config's, else quick)",
    )
    t.add_argument("--config", help="TOML file overriding the preset (see examples/tune.toml)")
    t.add_argument(
        "--envelope",
        help="TOML file with an [envelope] table to tune over (e.g. hexajax identify's "
        "envelope.toml; or [envelope] in --config)",
    )
    t.add_argument(
        "--method",
        choices=("adam", "cmaes", "random"),
        help="adam: gradients through the rollouts (default); cmaes, random: "
        "gradient-free baselines at the same rollout budget",
    )
    t.add_argument("--seed", type=int, help="noise keys and baseline sampling (default 0)")
    _sensors_option(t, "train and validation; test adds harsh after typical; default ideal")
    t.add_argument(
        "--controller",
        help="the controller tuned: tdc | indi | pid | px4, each with optional +wls +fdi "
        "+hold (default: the config's, else tdc; indi: the INDI form of the TDC; px4: PX4's "
        "controllers, docs/px4.md)",
    )

    t.add_argument(
        "--batch",
        metavar="FILE",
        help="CSV or TOML, one vehicle variant per row: tune every row in one "
        "vmapped run (tuning/variants.py); writes gains.parquet",
    )
    t.add_argument(
        "--list-gains",
        action="store_true",
        help="print the tunable gains of --controller with bounds and units, then exit",
    )
    _job_options(t, "tune")
    t.set_defaults(run=_tune)
    w = sub.add_parser("sweep", help="robustness sweep over faults, wind, vehicle, controllers")
    w.add_argument(
        "--preset",
        choices=("quick", "full"),
        help="axes and sizes (default: the config's, else quick)",
    )
    w.add_argument("--config", help="TOML file overriding the preset (see examples/sweep.toml)")
    _sensors_option(w, "replaces the sensors axis; default: the config's, else ideal")
    _job_options(w, "sweep")
    w.set_defaults(run=_sweep)
    c = sub.add_parser(
        "certify", help="certify gains over an uncertainty envelope (exit 0: certified, 1: not)"
    )
    c.add_argument("--gains", help="gains.json to certify (default: the paper's gains)")
    c.add_argument(
        "--controller",
        help="controller spec, e.g. tdc, indi+fdi (default: the gains file's, else tdc)",
    )
    _sensors_option(c, "replaces the envelope's presets; default typical and harsh")
    c.add_argument(
        "--envelope",
        help="TOML file with an [envelope] table (tuning/envelope.py; "
        "default: the documented default envelope)",
    )
    c.add_argument("--config", help="TOML file with a [vehicle] table (default: the Firefly)")
    c.add_argument(
        "--params",
        help="PX4 .params file or airframe script: certify these px4 gains (docs/px4.md)",
    )
    c.add_argument(
        "--members",
        type=int,
        default=2048,
        help="envelope draws besides the corners (default 2048)",
    )
    c.add_argument("--duration", type=float, default=6.0, help="flight length [s] (default 6)")
    c.add_argument(
        "--dt",
        type=float,
        default=0.01,
        help="control period [s] (default 0.01; PX4's rate loop: 0.0025)",
    )
    c.add_argument(
        "--manoeuvre",
        choices=("steps", "hold"),
        default="steps",
        help="steps: the tuning manoeuvre's ±5° attitude steps (default); hold: level "
        "attitude, as sweeps fly",
    )
    c.add_argument("--seed", type=int, help="draws and noise keys (default 0)")
    c.add_argument(
        "--pass-rate",
        type=float,
        default=0.95,
        help="share of controllable members that must pass (default 0.95)",
    )
    c.add_argument(
        "--max-crashes",
        type=int,
        default=0,
        help="crashes allowed among controllable members (default 0)",
    )
    c.add_argument(
        "--rms-deg",
        type=float,
        default=5.0,
        help="post-fault roll and pitch RMS of a pass [deg] (default 5)",
    )
    c.add_argument(
        "--adversarial-starts",
        type=int,
        default=64,
        help="gradient ascents on inertia, mass, gust, turbulence and shear inside the "
        "envelope (tuning/adversary.py; default 64, 0: none)",
    )
    c.add_argument(
        "--adversarial-steps", type=int, default=8, help="gradient steps per ascent (default 8)"
    )
    c.add_argument("--out", help="output directory (default runs/certify-<time>)")
    c.add_argument("--force", action="store_true", help="replace an existing --out")
    c.add_argument("--no-progress", action="store_true", help="no progress bar")
    _cache_option(c)
    c.set_defaults(run=_certify)
    a = sub.add_parser("acai", help="available control authority index of a rotor health state")
    a.add_argument("--config", help="TOML file with a [vehicle] table (default: the Firefly)")
    a.add_argument("--layout", choices=("PNPNPN", "PPNNPN"), help="override the vehicle's")
    a.add_argument("--mass", type=float, help="[kg] (default: the vehicle's, 1.53)")
    a.add_argument("--arm-length", type=float, help="[m] (default: the vehicle's, 0.215)")
    a.add_argument("--max-rotor-thrust", type=float, help="[N] (default b Ω_max² = 7.505 N)")
    a.add_argument("--moment-ratio", type=float, help="d/b [m] (default 0.016)")
    a.add_argument("--health", help="η per rotor, e.g. 1,1,0,1,1,1 (default: all 1)")
    a.add_argument("--no-yaw", action="store_true", help="give up yaw (3-axis index)")
    a.add_argument("--json", action="store_true", help="print JSON")
    a.set_defaults(run=_acai)
    x = sub.add_parser("export", help="write tuned px4 gains as a PX4 parameter file (.params)")
    x.add_argument(
        "--px4",
        required=True,
        metavar="GAINS.json",
        help="gains.json of a px4 tune (hexajax tune --controller px4)",
    )
    x.add_argument(
        "--vehicle",
        help="TOML file with a [vehicle] table whose rotor geometry "
        "gives CA_ROTOR* (default: the gains file's own, else its vehicle's)",
    )
    x.add_argument("--out", help="the .params file (default: px4.params next to GAINS.json)")
    x.add_argument(
        "--force", action="store_true", help="replace an existing --out that hexajax wrote"
    )
    x.set_defaults(run=_export)
    from hexajax.cli import identify

    i = sub.add_parser(
        "identify",
        help="identify the vehicle, its motors and rotor health "
        "from flight logs (vehicle.toml, envelope.toml)",
    )
    identify.add_arguments(i)
    i.set_defaults(run=identify.run)
    return p


def _one_cpu_device_per_core():
    """Expose one XLA CPU device per usable core (before jax starts its backend), so that sweeps
    shard their members over every core: 1.6x on 2 cores (experiments/PERF_NOTES.md). Unsharded
    work is not slowed down (measured); GPU devices are unaffected. A device count the user
    set in XLA_FLAGS wins."""
    from hexajax.sharding import HOST_DEVICES_FLAG, with_host_devices

    flags = os.environ.get("XLA_FLAGS", "")
    if HOST_DEVICES_FLAG in flags:
        return
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    if cores and cores > 1:
        os.environ["XLA_FLAGS"] = with_host_devices(flags, cores)


def _quiet_xla_logs():
    """Keep XLA's C++ log lines (LOG(ERROR) and below) off the terminal, unless the user set
    TF_CPP_MIN_LOG_LEVEL: its slow-operation alarm ("Very slow compile? If you want to file a
    bug...") fires after two minutes of any compile and means nothing to a user; a real failure
    still reaches them as a Python exception. Read when jax's backend starts."""
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")


def _check_seed(seed):
    from hexajax.schema import SEED_MAX

    if seed is not None and not 0 <= seed <= SEED_MAX:
        raise ConfigError(f"--seed: must be an integer from 0 to {SEED_MAX}, got {seed}")


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split())


def main(argv=None) -> int:
    """Run one command; bad input is one line on stderr and exit status 2. Ctrl-C and SIGTERM
    stop at the next safe point with exit status 128 + signal (130, 143)."""
    return _main(parser().parse_args(argv))


def _main(args) -> int:
    args.notices = notices.Notices(
        lambda message: print(
            f"hexajax {args.command}: warning: {_one_line(message)}", file=sys.stderr
        )
    )
    with args.notices.capturing("matplotlib"):  # its config-directory warning, at import
        return _run(args)


def _run(args) -> int:
    import matplotlib

    matplotlib.use("Agg")  # files only; chosen here, not at import (notebooks plot inline)
    cache, damaged = None, []

    def show(message, *_, **__):
        if compile_cache.is_damage_warning(message):  # jax's, several lines: one of ours
            if not damaged:  # held like any notice: a bad input's error comes alone
                args.notices.add(
                    f"a damaged compilation cache entry in {cache} was ignored; "
                    "compiling afresh and storing it again"
                )
            damaged.append(message)
            if cache is not None:  # now, before jax writes the fresh compile (it keeps a file)
                try:
                    compile_cache.remove_unreadable(cache)
                except OSError:  # a cache we cannot clean is not an error of the run
                    pass
            return
        args.notices.add(str(message))  # after the input is checked, or never

    with interrupt.handle_signals(), warnings.catch_warnings():
        warnings.simplefilter("always", UserWarning)  # ours: each is one line worth reading
        warnings.showwarning = show
        try:
            interrupt.check()  # a signal while starting up
            if not getattr(args, "no_cache", True) and not getattr(args, "list_gains", False):
                cache = compile_cache.enable()
            code = args.run(args)
            args.notices.release()  # a command that compiled nothing (acai, --list-gains)
            return code
        except ConfigError as e:
            print(f"hexajax {args.command}: error: {_one_line(e)}", file=sys.stderr)
            return 2
        except KeyboardInterrupt as e:
            print(f"hexajax {args.command}: interrupted; nothing was written", file=sys.stderr)
            return 128 + interrupt.signum_of(e)
        except OSError as e:  # the file system said no (disk full, read-only, quota...)
            where = f"{e.filename}: " if e.filename else ""
            print(
                f"hexajax {args.command}: error: {where}{e.strerror or _one_line(e)}",
                file=sys.stderr,
            )
            return 2


def entry() -> int:
    """The ``hexajax`` console script: ``main`` on one CPU device per core. Signal handlers go
    in first (a Ctrl-C while jax loads is honoured, not swallowed by a gc callback); an
    interrupted run ends with ``os._exit``: interpreter shutdown with XLA's threads still
    running is what turned Ctrl-C into a segmentation fault."""
    with interrupt.handle_signals():
        args = parser().parse_args()  # --help, --version, a bad option: done before jax loads
        _one_cpu_device_per_core()
        _quiet_xla_logs()
        code = _main(args)
    if code > 128:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code
