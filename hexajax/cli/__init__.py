"""Command-line interface: ``hexajax simulate``, ``reproduce``, ``tune``, ``sweep``,
``certify``, ``acai``, ``export``, ``identify``: one module per command (``add_arguments``
declares its options, ``run`` does it), the options they share in ``hexajax.cli.common``.

Bad input gets one line on stderr naming the field and the allowed values, exit status 2.
"""

from __future__ import annotations

# The signal handlers went in with the hexajax package (hexajax/__init__.py), before numpy.
import argparse
import importlib
import os
import sys
import warnings

# Only light modules here: the console script installs its signal handlers before jax loads.
from hexajax import compile_cache, interrupt, notices
from hexajax.cli.common import SENSOR_PRESETS, Parser
from hexajax.errors import ConfigError

__all__ = ["COMMANDS", "SENSOR_PRESETS", "entry", "main", "parser"]

# name: (module in hexajax/cli/, the line `hexajax --help` shows)
COMMANDS = {
    "simulate": ("simulate", "fly one scenario (default: the paper's §4 flight)"),
    "reproduce": ("reproduce", "the paper's §4 example: TDC vs PID, with and without wind"),
    "tune": ("tune", "tune a controller's gains on a fault/wind ensemble (main job)"),
    "sweep": ("sweep", "robustness sweep over faults, wind, vehicle, controllers"),
    "certify": (
        "certify",
        "certify gains over an uncertainty envelope (exit 0: certified, 1: not)",
    ),
    "acai": ("acai", "available control authority index of a rotor health state"),
    "export": ("export", "write tuned px4 gains as a PX4 parameter file (.params)"),
    "identify": (
        "identify",
        "identify the vehicle, its motors and rotor health from flight logs "
        "(vehicle.toml, envelope.toml)",
    ),
}


def parser() -> argparse.ArgumentParser:
    from hexajax import __version__

    p = Parser(prog="hexajax", description="Fault-tolerant hexacopter simulation (JAX).")
    p.add_argument("--version", action="version", version=f"hexajax {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser)
    for name, (module, help_line) in COMMANDS.items():
        command = importlib.import_module(f"hexajax.cli.{module}")
        c = sub.add_parser(name, help=help_line)
        command.add_arguments(c)
        c.set_defaults(run=command.run)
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


MULTI_OUTPUT_FUSION = "xla_cpu_use_multi_output_fusion"
BACKEND_OPTIONS = "--xla_backend_extra_options"
FUSION_ENV = "HEXAJAX_MULTI_OUTPUT_FUSION"  # 0: leave XLA's default (no multi-output fusion)


def cpu_multi_output_fusion(px4: bool = False):
    """Let XLA CPU fuse a producer with all its consumers into one loop (multi-output fusion,
    off by default in jaxlib 0.10.2; before jax starts its backend). A robust tune's wall and
    compile time fall to about 0.6x, with the same tuned costs to round-off (docs/benchmarks.md,
    "Multi-output fusion"). Added to backend options the user set; HEXAJAX_MULTI_OUTPUT_FUSION=0
    turns it off, =1 on. GPUs ignore it.

    Not for a command that flies PX4's controller (``px4``, ``flies_px4``), unless asked: its
    attitude law's quaternion chain then fuses into one loop that XLA's fusion emitter computes
    once per use of each intermediate: a PX4 flight ran 15-30x slower (docs/benchmarks.md)."""
    flags = os.environ.get("XLA_FLAGS", "")
    asked = os.environ.get(FUSION_ENV, "").strip()
    if asked == "0" or (px4 and asked != "1") or MULTI_OUTPUT_FUSION in flags:
        return
    kept = [f for f in flags.split() if not f.startswith(BACKEND_OPTIONS + "=")]
    mine = [f.split("=", 1)[1] for f in flags.split() if f.startswith(BACKEND_OPTIONS + "=")]
    options = ",".join([*filter(None, mine), MULTI_OUTPUT_FUSION])
    os.environ["XLA_FLAGS"] = " ".join([*kept, f"{BACKEND_OPTIONS}={options}"])


def _quiet_xla_logs():
    """Keep XLA's C++ log lines (LOG(ERROR) and below) off the terminal, unless the user set
    TF_CPP_MIN_LOG_LEVEL: its slow-operation alarm ("Very slow compile? If you want to file a
    bug...") fires after two minutes of any compile and means nothing to a user; a real failure
    still reaches them as a Python exception. Read when jax's backend starts."""
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")


def xla_options(px4: bool = False):
    """What the console script sets in the environment before jax starts its backend;
    ``px4``: the command flies PX4's controller (``flies_px4``)."""
    _one_cpu_device_per_core()
    cpu_multi_output_fusion(px4)
    _quiet_xla_logs()


def flies_px4(args) -> bool:
    """Whether a command line flies PX4's controller: its ``--controller`` (which overrides any
    file's) or ``--params``, else its ``--config`` file's (or a resumed run's config.json's or
    sweep.json's) controller(s) or ``[px4]`` table, its ``--gains`` file's spec. Read before
    jax starts, so never an error: a file it cannot read or make sense of is the command's to
    report, in its own words."""
    if getattr(args, "params", None):
        return True
    if getattr(args, "controller", None):
        return _px4_spec(args.controller)
    try:
        return any(_px4_spec(spec) for spec in _named_specs(args))
    except Exception:  # noqa: BLE001 - the command reports a bad file in one line, later
        return False


def _px4_spec(spec) -> bool:
    return isinstance(spec, str) and spec.strip().startswith("px4")


def _named_specs(args) -> list:
    """The controller specs that the command line's files name ("px4" for a [px4] table)."""
    from hexajax.userfiles import load_json, load_toml

    tables = [load_toml(args.config, "--config")] if getattr(args, "config", None) else []
    out = getattr(args, "out", None)
    if getattr(args, "resume", False) and out:  # the config the run was started with
        if os.path.isfile(os.path.join(out, "sweep.json")):
            tables.append(load_json(os.path.join(out, "sweep.json"), "--resume")["config"]["raw"])
        else:
            tables.append(load_json(os.path.join(out, "config.json"), "--resume"))
    specs: list = []
    for table in tables:
        specs += ["px4"] if "px4" in table else []
        controllers = table.get("controllers", [])  # a sweep's: SPEC or SPEC:FILE
        specs += [table.get("controller")] + (controllers if isinstance(controllers, list) else [])
    if getattr(args, "gains", None):
        data = load_json(args.gains, "--gains")
        specs.append(data.get("spec") or data.get("controller"))
    return specs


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
    cache = None
    damaged: list[str] = []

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
            if getattr(args, "backend", None):
                from hexajax import kernel

                kernel.set_backend(args.backend)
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
        xla_options(px4=flies_px4(args))
        code = _main(args)
    if code > 128:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code
