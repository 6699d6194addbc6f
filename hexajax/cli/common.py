"""What every command shares: the one-line parser, the options declared once (``--config``,
``--out``/``--force``/``--resume``, ``--sensors``, ``--controller``, ``--no-cache``), the run
directory's path and inputs, the resume guard, and the lines a command prints.

Only light modules at import: the console script installs its signal handlers before jax loads.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import sys
from pathlib import Path

from hexajax.errors import ConfigError
from hexajax.userfiles import load_config as load

__all__ = [
    "SENSOR_PRESETS",
    "Parser",
    "add_cache",
    "add_controller",
    "add_declared",
    "add_output",
    "add_sensors",
    "announce",
    "check_resume",
    "check_seed",
    "config_vehicle",
    "envelope_file",
    "input_digests",
    "inputs",
    "interrupted",
    "job",
    "label",
    "load",
    "options",
    "out_dir",
    "warn_latency",
]

SENSOR_PRESETS = ("ideal", "typical", "harsh")  # hexajax.sensors.PRESET_NAMES (jax-free here)
CONTROLLERS = (
    "tdc | indi | pid | px4, each with optional +wls +fdi +hold (indi: the INDI form of the "
    "TDC; px4: PX4's attitude/rate control and allocation, docs/px4.md; tdc+fdi: fault "
    "detection and the fault-aware allocator, docs/fault_tolerance.md)"
)


class Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit status 2
        self.exit(2, f"{self.prog}: error: {message}\n")


# --- options, each declared once -------------------------------------------------------------


def add_cache(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--no-cache",
        action="store_true",
        help="do not use the persistent compilation cache (hexajax/compile_cache.py; "
        "also HEXAJAX_NO_CACHE=1)",
    )
    p.add_argument(
        "--backend",
        choices=("xla", "kernel"),
        help="how flights run on the CPU: xla (default), or kernel: each step fused into one "
        "C++ loop generated from its jaxpr, gradients still through XLA (docs/kernel.md; also "
        "HEXAJAX_BACKEND)",
    )


def add_output(
    p: argparse.ArgumentParser,
    command: str,
    *,
    resume: bool = False,
    progress: bool = True,
    cache: bool = True,
    what: str = "",
) -> None:
    """``--out`` and ``--force`` (and ``--resume``, ``--no-progress``, ``--no-cache``)."""
    p.add_argument("--out", help=what or f"output directory (default runs/{command}-<time>)")
    p.add_argument("--force", action="store_true", help="replace an --out that hexajax wrote")
    if resume:
        p.add_argument("--resume", action="store_true", help=f"continue the {command} in --out")
    if progress:
        p.add_argument("--no-progress", action="store_true", help="no progress bar")
    if cache:
        add_cache(p)


def add_sensors(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument(
        "--sensors",
        choices=SENSOR_PRESETS,
        help=f"sensor preset: ideal reads the true state; typical and harsh add IMU "
        f"noise, vibration, an estimator and latency ({what})",
    )


def add_controller(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--controller", help=f"controller spec: {CONTROLLERS} ({what})")


def add_declared(p: argparse.ArgumentParser, cls, skip: tuple[str, ...] = ()) -> None:
    """One option per declared field of ``cls`` (``hexajax.fields``), ``--name-with-dashes``,
    its help the declaration's meaning, unit and default; left out, a field keeps its config's
    value (``options``)."""
    from hexajax.fields import specs

    for name, spec in specs(cls).items():
        if name in skip:
            continue
        default = getattr(cls(), name)
        unit = f" {spec.unit}" if spec.unit else ""
        kind = str if isinstance(default, str) else type(default)
        p.add_argument(
            f"--{name.replace('_', '-')}",
            type=kind,
            choices=spec.choices or None,
            help=f"{spec.doc} (default {default:g}{unit})"
            if isinstance(default, (int, float))
            else f"{spec.doc} (default {default})",
        )


def options(args, cls, table: dict, where: str, cli: dict | None = None):
    """``cls`` read from a config's ``table`` (``where``: its path, e.g. "certify."), with the
    options given on the command line laid over it, each checked against the same
    declaration in its own spelling (``--k-sigma``). ``cli``: the given values, default
    every declared field whose option is not None."""
    import dataclasses

    from hexajax import schema
    from hexajax.fields import specs

    opts = schema.read(table, cls, where)
    if cli is None:
        cli = {
            name: getattr(args, name)
            for name in specs(cls)
            if getattr(args, name, None) is not None
        }
    if not cli:
        return opts
    dashed = {name.replace("_", "-"): value for name, value in cli.items()}
    checked = schema.read(dashed, cls, "--", spelling=lambda name: name.replace("_", "-"))
    return dataclasses.replace(opts, **{name: getattr(checked, name) for name in cli})


# --- the run directory ------------------------------------------------------------------------


def out_dir(args, command: str) -> Path:
    """``--out`` (an empty one is refused by rundir.check_out), default runs/COMMAND-<time>."""
    if args.out is not None:
        return Path(args.out) if args.out.strip() else args.out
    return Path("runs") / f"{command}-{_dt.datetime.now():%Y%m%d-%H%M%S}"


def inputs(args) -> list:
    """The files a run reads, which --force must never delete."""
    names = ("config", "gains", "batch", "envelope", "params")
    logs = [text.split("@")[0] for text in getattr(args, "logs", None) or ()]
    return [getattr(args, name, None) for name in names] + logs


def input_digests(args) -> dict:
    """{file: SHA-256} of every file the command read (its identity in what it writes)."""
    from hexajax.userfiles import sha256

    return {str(Path(p).resolve()): sha256(p, p) for p in inputs(args) if p}


def check_resume(args, command: str, own: str, options: tuple[str, ...]) -> None:
    """The resume guard of a resumable job: ``--out`` names the run, no ``--force``, and none of
    ``options`` given (the run's own config, ``own``, is used)."""
    if not args.resume:
        return
    if not args.out:
        raise ConfigError(f"--resume: name the {command} to continue with --out DIR")
    given = [f"--{n}" for n in options if getattr(args, n)]
    if given:
        raise ConfigError(f"--resume: {own} is used; drop {', '.join(given)}")
    if args.force:
        raise ConfigError("--resume: cannot be combined with --force")


def job(args) -> dict:
    """The options of a resumable job as its runner takes them."""
    return dict(resume=args.resume, force=args.force, progress=not args.no_progress)


def interrupted(command: str, out, kept: str, signum: int) -> int:
    """Where an interrupted job stands and how to continue it; the exit status."""
    print(
        f"hexajax {command}: interrupted; {kept}; continue with "
        f"`hexajax {command} --out {out} --resume`",
        file=sys.stderr,
    )
    return 128 + signum


# --- inputs every command reads the same way --------------------------------------------------


def check_seed(seed) -> None:
    from hexajax.schema import SEED_MAX

    if seed is not None and not 0 <= seed <= SEED_MAX:
        raise ConfigError(f"--seed: must be an integer from 0 to {SEED_MAX}, got {seed}")


def config_vehicle(args):
    """The [vehicle] of ``--config`` (a file that may hold only that table), else the default."""
    from hexajax.config import vehicle_only
    from hexajax.schema import check_keys
    from hexajax.vehicle import VehicleParams

    if not args.config:
        return VehicleParams.default()
    doc = load(args.config)
    check_keys(doc, {"vehicle"}, f"--config: {args.config}")  # this command reads nothing else
    return vehicle_only(doc)


def envelope_file(args) -> dict | None:
    """The [envelope] table of ``--envelope FILE`` (tune, certify), None without one."""
    from hexajax.schema import check_keys, read_table

    if not args.envelope:
        return None
    doc = load(args.envelope, "--envelope")
    check_keys(doc, {"envelope"}, f"--envelope: {args.envelope}")
    return read_table(doc, "envelope", f"--envelope: {args.envelope}: ")


# --- what a command prints --------------------------------------------------------------------


def announce(args, line: str) -> None:
    """The input is checked and compiling starts: the held notices (hexajax.notices), then
    ``line``."""
    args.notices.release()
    print(line, file=sys.stderr, flush=True)


def label(controller) -> str:
    """The controller as a spec names it: its form and features (e.g. "indi+fdi")."""
    from hexajax.control.loop import features_of
    from hexajax.gains_file import form_of

    return form_of(controller) + features_of(controller).suffix


def warn_latency(command: str, controllers, vehicle, presets) -> None:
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
