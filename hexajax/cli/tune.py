"""``hexajax tune``: tune a controller's gains on a fault/wind ensemble, the main job
(tuning/run.py); ``--batch`` tunes every vehicle variant of a file in one vmapped run
(tuning/batch.py). Resumable: ``--out DIR --resume``."""

from __future__ import annotations

from pathlib import Path

from hexajax import rundir
from hexajax.cli import common
from hexajax.errors import ConfigError

# Options that shape a tune: a resumed run takes them from its own config.json.
SHAPING = ("preset", "config", "envelope", "method", "seed", "sensors", "controller", "batch")


def add_arguments(p) -> None:
    p.add_argument(
        "--preset",
        choices=("quick", "paper", "full"),
        help="ensemble and budget (default: the config's, else quick)",
    )
    p.add_argument("--config", help="TOML file overriding the preset (see examples/tune.toml)")
    p.add_argument(
        "--envelope",
        help="TOML file with an [envelope] table to tune over (e.g. hexajax identify's "
        "envelope.toml; or [envelope] in --config)",
    )
    p.add_argument(
        "--method",
        choices=("adam", "cmaes", "random"),
        help="adam: gradients through the rollouts (default); cmaes, random: "
        "gradient-free baselines at the same rollout budget",
    )
    p.add_argument("--seed", type=int, help="noise keys and baseline sampling (default 0)")
    common.add_sensors(p, "train and validation; test adds harsh after typical; default ideal")
    common.add_controller(p, "default: the config's, else tdc")
    p.add_argument(
        "--batch",
        metavar="FILE",
        help="CSV or TOML, one vehicle variant per row: tune every row in one "
        "vmapped run (tuning/variants.py); writes gains.parquet",
    )
    p.add_argument(
        "--list-gains",
        action="store_true",
        help="print the tunable gains of --controller with bounds and units, then exit",
    )
    common.add_output(p, "tune", resume=True)


def config(args):
    """The tune's config: the resumed run's own config.json, else the preset, ``--config``,
    ``--envelope`` and the options."""
    from hexajax.userfiles import load_json
    from tuning import config as tune_config

    common.check_resume(args, "run", "the run's own config.json", SHAPING)
    if args.resume:
        rundir.check_out(args.out, resume=True)
        path = Path(args.out) / "config.json"
        raw = load_json(path, "--resume")
        try:
            return tune_config.build(raw)
        except ConfigError as e:
            raise ConfigError(f"--resume: {path} is not a valid tune config ({e})") from None
    common.check_seed(args.seed)
    raw = common.load(args.config) if args.config else {}
    envelope = common.envelope_file(args)
    if envelope is not None:
        if "envelope" in raw:
            raise ConfigError(
                f"--envelope: {args.config} has its own [envelope]; give one of the two"
            )
        raw = raw | {"envelope": envelope}
    return tune_config.build(
        raw, args.preset, args.method, args.seed, sensors=args.sensors, controller=args.controller
    )


def run(args) -> int:
    from tuning.report import edge_note
    from tuning.run import TuneInterrupted, prepare_output, tune

    if args.list_gains:
        return list_gains(args)
    cfg = config(args)
    out = common.out_dir(args, "tune")
    kept = Path(out) / "batch.json"  # a batch job's variants, for --resume
    batch = (
        args.batch
        if args.batch is not None
        else (str(kept) if args.resume and kept.is_file() else None)
    )
    if batch == "":
        raise ConfigError("--batch: name a CSV, TOML or JSON file of vehicle variants")
    if batch is not None:
        return run_batch(args, cfg, batch, out)
    prepare_output(out, args.resume, args.force, create=False, inputs=common.inputs(args))
    sizes = ", ".join(f"{s} {spec.size}" for s, spec in cfg.splits.items())
    what = (
        f"preset {cfg.preset}, controller {cfg.kind}, method {cfg.method}, "
        f"{len(cfg.free)} free gains, members {sizes}"
    )

    def announce():
        common.announce(
            args, f"hexajax tune: {what}, {cfg.flight.duration:g} s flights (compiling...)"
        )

    try:
        summary = tune(cfg, out, **common.job(args), announce=announce)
    except TuneInterrupted as e:
        return interrupted(e, out)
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
    if summary.get("at_edge"):  # absent in a summary.json written before it was
        print(f"note: {edge_note(summary)}")
    print(
        "verdict: "
        + (
            "OK: better than the start, no new crashes, certified"
            if verdict["ok"]
            else "NOT OK (see the warnings above and REPORT.md)"
        )
    )
    return 0


def interrupted(e, out) -> int:
    done = f"{e.done}; " if e.done else ""
    return common.interrupted("tune", out, f"{done}checkpoint saved in {e}", e.signum)


def run_batch(args, cfg, path, out) -> int:
    from tuning import batch, variants
    from tuning.run import TuneInterrupted, prepare_output

    if args.resume and not Path(path).is_file():
        raise ConfigError(f"--resume: {path} is missing")
    rows, vehicles = variants.read(path, cfg.raw.get("vehicle"))
    cfgs = batch.configs(cfg, vehicles, list(rows["name"]))  # valid before --out is touched
    prepare_output(out, args.resume, args.force, create=False, inputs=common.inputs(args))

    def announce():
        common.announce(
            args,
            f"hexajax tune --batch: {len(rows)} variants, controller {cfg.kind}, "
            f"preset {cfg.preset}, {cfg.splits['train'].size} training members each, "
            f"{cfg.flight.duration:g} s flights (compiling...)",
        )

    try:
        summary = batch.tune_batch(
            cfg, rows, vehicles, out, **common.job(args), announce=announce, cfgs=cfgs
        )
    except TuneInterrupted as e:
        return interrupted(e, out)
    t = summary["test_cost"]
    print(
        f"{summary['variants']} variants: mean test cost {t['start']:.2f} -> {t['tuned']:.2f} "
        f"deg^2 s; {summary['iterations']} steps in {summary['wall_s']:.0f} s; wrote {out}/ "
        "(gains.parquet, gains/, REPORT.md)"
    )
    return 0


def list_gains(args) -> int:
    """Print the tunable gains of ``--controller`` (else the config's) with their bounds."""
    from hexajax.control.features import check_spec
    from hexajax.gains_file import paper_controller
    from tuning import config as tune_config
    from tuning.params import catalogue

    raw = common.load(args.config) if args.config else {}
    kind = args.controller or tune_config.build(raw).kind
    check_spec(kind, "--controller")
    print(
        f"tunable gains of the {kind} controller (free = [...] in a tune config; bounds per "
        "unit model inertia where marked):"
    )
    for name, r in catalogue(paper_controller(kind)).items():
        per = " × inertia" if r.per_inertia else ""
        print(f"  {name:28s} [{r.lo:g}, {r.hi:g}]{per} {r.unit}  {r.why}")
    return 0
