"""``hexajax identify LOG[@START:END] [LOG...]``: the vehicle, its motors and each rotor's health
from flight logs (docs/identification.md). One module per command: ``add_arguments`` declares
its options, ``run`` does it."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from hexajax.cli import common
from hexajax.errors import ConfigError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "logs",
        nargs="+",
        metavar="LOG[@START:END]",
        help="flight logs (PX4 ULog, ArduPilot DataFlash .bin, Crazyflie uSD, CSV); "
        "@START:END keeps that window of the log [s]",
    )
    p.add_argument(
        "--config",
        required=True,
        help="TOML with the vehicle's [vehicle] (its mass, geometry and "
        "the prior of what the log cannot determine) and an optional [identify]",
    )
    p.add_argument(
        "--k-sigma",
        type=float,
        help="envelope.toml spans ± k standard errors (default 3; [identify] k_sigma)",
    )
    p.add_argument(
        "--hold",
        action="append",
        metavar="NAME",
        help="hold a parameter at the [vehicle]'s value (repeatable; [identify] hold)",
    )
    common.add_output(p, "identify")


def log_specs(values: list[str]) -> list[tuple[str, tuple[float, float] | None]]:
    """(path, window) of each ``LOG[@START:END]``: an ``@`` after an existing file's name
    starts its window, which must be two numbers of seconds, start before end."""
    out: list[tuple[str, tuple[float, float] | None]] = []
    for text in values:
        path, at, window_text = text.rpartition("@")
        if not at or not Path(path).exists():
            out.append((text, None))
            continue
        start, colon, end = window_text.partition(":")
        try:
            window = (float(start), float(end))
        except ValueError:
            window = None
        if not colon or window is None or not all(map(math.isfinite, window)):
            raise ConfigError(
                f"{text}: the window after @ must be START:END in seconds of the log's clock, "
                f"got {window_text!r}"
            )
        if not window[0] < window[1]:
            raise ConfigError(f"{text}: the window's start must be before its end")
        out.append((path, window))
    return out


def options(args, doc: dict):
    from hexajax import schema
    from hexajax.identify.run import Options

    cli = {"k_sigma": args.k_sigma} if args.k_sigma is not None else {}
    if args.hold:
        cli["hold"] = list(args.hold)
    return common.options(args, Options, schema.read_table(doc, "identify"), "identify.", cli)


def run(args) -> int:
    import sys

    from hexajax import rundir
    from hexajax.config import read_vehicle
    from hexajax.schema import check_keys

    specs = log_specs(args.logs)
    doc = common.load(args.config)
    check_keys(doc, {"vehicle", "identify"}, f"--config: {args.config}")
    if "vehicle" not in doc or "mass" not in doc["vehicle"]:
        raise ConfigError(
            "--config: a [vehicle] table with the vehicle's mass is needed (a log's "
            "accelerations give thrust / mass only); see examples/crazyflie.toml"
        )
    vehicle = read_vehicle(doc)
    opts = options(args, doc)
    out = common.out_dir(args, "identify")
    inputs = [args.config, *(path for path, _ in specs)]
    rundir.check_out(out, force=args.force, inputs=inputs)

    def progress(message):
        if not args.no_progress:
            print(f"hexajax identify: {message}", file=sys.stderr, flush=True)

    from hexajax.identify import write
    from hexajax.identify.run import identify

    result = identify(specs, vehicle, opts, progress)
    with rundir.staged(out, force=args.force, command="identify", inputs=inputs) as tmp:
        written = write.write(result, Path(tmp), opts.k_sigma, [str(p) for p, _ in specs])
    for w in result.warnings:
        print(f"hexajax identify: warning: {w}", file=sys.stderr)
    oe, ee = result.metrics["output error"], result.metrics["equation error"]
    roll = "angular_acceleration_x"
    print(
        f"hexajax identify: wrote {out}/ ({', '.join(written)}); held-out R² of roll angular "
        f"acceleration {oe[roll]['r2']:.3f} (equation error {ee[roll]['r2']:.3f})"
    )
    return 0
