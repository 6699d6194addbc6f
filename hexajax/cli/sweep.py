"""``hexajax sweep``: a robustness sweep over faults, wind, vehicle and controllers
(hexajax/sweep/). Resumable: ``--out DIR --resume``."""

from __future__ import annotations

from pathlib import Path

from hexajax import rundir
from hexajax.cli import common
from hexajax.errors import ConfigError

SHAPING = ("preset", "config", "sensors")  # a resumed sweep takes them from its manifest


def add_arguments(p) -> None:
    p.add_argument(
        "--preset",
        choices=("quick", "full"),
        help="axes and sizes (default: the config's, else quick)",
    )
    p.add_argument("--config", help="TOML file overriding the preset (see examples/sweep.toml)")
    common.add_sensors(p, "replaces the sensors axis; default: the config's, else ideal")
    common.add_output(p, "sweep", resume=True)


def config(args, out):
    """The sweep's config: a resumed sweep's own (in its manifest), else the preset and
    ``--config``."""
    from hexajax.sweep import config as sweep_config
    from hexajax.sweep import runner

    common.check_resume(args, "sweep", "", ())
    saved = None
    if args.resume:  # the sweep's own config, as tune --resume uses its config.json
        rundir.check_out(out, resume=True)
        saved = runner.read_manifest(out).get("config")
    if saved is not None:
        own = f"the sweep's own config (in {out}/{runner.MANIFEST})"
        common.check_resume(args, "sweep", own, SHAPING)
        try:
            return sweep_config.build(saved["raw"], base_dir=Path(saved["base_dir"]))
        except (ConfigError, KeyError, TypeError) as e:
            raise ConfigError(
                f"--resume: {out}/{runner.MANIFEST} holds no valid sweep config ({e})"
            ) from None
    # a new sweep (or one whose sweep.json predates the saved config)
    raw, base = {}, Path.cwd()
    if args.config:
        raw, base = common.load(args.config), Path(args.config).resolve().parent
    return sweep_config.build(raw, args.preset, base_dir=base, sensors=args.sensors)


def run(args) -> int:
    from hexajax.sweep import runner, sweep

    out = common.out_dir(args, "sweep")
    cfg = config(args, out)
    gains = [c.gains_file for c in cfg.controllers if c.gains_file]
    rundir.check_out(
        out,
        force=args.force,
        resume=args.resume,
        resumable=True,
        inputs=common.inputs(args) + gains,
    )
    if args.resume:
        runner.check_resumable(out, cfg)
    flown = [(c.name, runner.controller_of(c, cfg.vehicle)) for c in cfg.controllers]
    common.warn_latency("sweep", flown, cfg.vehicle, cfg.sensors)
    common.announce(
        args,
        f"hexajax sweep: preset {cfg.preset}, {cfg.size} flights of "
        f"{cfg.duration:g} s, controllers {', '.join(c.name for c in cfg.controllers)} "
        "(compiling...)",
    )
    try:
        info = sweep(cfg, out, **common.job(args))
    except runner.SweepInterrupted as e:
        return common.interrupted("sweep", out, f"finished chunks are in {out}/chunks", e.signum)
    rates = ", ".join(f"{c} {v['success_rate']:.3f}" for c, v in info["by_controller"].items())
    print(
        f"{info['members']} flights in {info['wall_s']:.1f} s; success rate {rates}; "
        f"{info['controller_failures']} controller failures, {info['infeasible_crashes']} "
        f"crashes in infeasible cases; wrote {out}/ (results.parquet, REPORT.md)"
    )
    return 0
