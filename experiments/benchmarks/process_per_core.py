"""Issue 33, lever 3: one single-device process per core against one process with a device per
core, for a whole sweep.

The quick sweep (`hexajax sweep --preset quick`: 2,880 flights of 6 s, float32, XLA with the
console script's flags) run (a) in one process with one XLA CPU device per core, as `hexajax
sweep` runs it, and (b) in one process per core, each with one device, joined by
jax.distributed on localhost (gloo collectives; docs/scaling.md, "Several hosts"). Fresh
processes, no compilation cache, alternating rounds; each variant's wall from start to the last
process's exit, and the sweep's own flight time (its manifest's wall_s).

    python experiments/benchmarks/process_per_core.py [--rounds 2] [--preset quick]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from unittest import mock

from timing import cpu_model  # this folder is on sys.path when run as a script

ROOT = Path(__file__).resolve().parents[2]
CHILD = """
import sys
import jax
n, pid, port, out, preset = sys.argv[1:6]
if int(n) > 1:
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(
        coordinator_address=f"127.0.0.1:{port}", num_processes=int(n), process_id=int(pid)
    )
from hexajax.sweep import config, sweep
sweep(config.build(preset=preset), out, progress=False)
"""


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run(processes: int, devices: int, preset: str, timeout: float = 3600) -> dict:
    """Wall of one sweep on ``processes`` processes of ``devices`` XLA devices each, with the
    console script's XLA options (``hexajax.cli.xla_options``) and no compilation cache."""
    from hexajax import cli
    from hexajax.sharding import host_devices_env

    env = host_devices_env(devices)
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    env.update(PYTHONPATH=str(ROOT), HEXAJAX_NO_CACHE="1")
    with mock.patch.dict(os.environ, env, clear=True):  # as the console script sets them
        cli.xla_options()
        env = dict(os.environ)
    scratch = Path(tempfile.mkdtemp(prefix="hexajax-ppc-"))
    out, port = scratch / "sweep", _port()
    logs = [open(scratch / f"stderr{i}.txt", "w") for i in range(processes)]
    start = time.perf_counter()
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", CHILD, str(processes), str(i), str(port), str(out), preset],
            env=env,
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=logs[i],
        )
        for i in range(processes)
    ]
    try:
        for p in procs:
            p.wait(timeout=max(1.0, timeout - (time.perf_counter() - start)))
        wall = time.perf_counter() - start
        failed = [i for i, p in enumerate(procs) if p.returncode]
        if failed:
            err = (scratch / f"stderr{failed[0]}.txt").read_text()
            sys.exit(f"sweep process {failed[0]} failed: {err.strip()[-1500:]}")
        flights = json.loads((out / "sweep.json").read_text())["wall_s"]
    finally:  # never leave a process holding the cores
        for p in procs:
            if p.poll() is None:
                p.kill()
        for f in logs:
            f.close()
        shutil.rmtree(scratch, ignore_errors=True)
    return dict(processes=processes, devices=devices, wall_s=round(wall, 1), flights_s=flights)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--preset", default="quick")
    args = p.parse_args()
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    cores = cores or 1
    print(f"# {cpu_model()}, {cores} cores; hexajax sweep --preset {args.preset}", flush=True)
    walls: dict[str, list[float]] = {"one process": [], "a process per core": []}
    for r in range(args.rounds):
        for label, shape in (("one process", (1, cores)), ("a process per core", (cores, 1))):
            row = run(*shape, args.preset)
            walls[label].append(row["wall_s"])
            print(json.dumps(dict(round=r, variant=label, **row)), flush=True)
    one, many = min(walls["one process"]), min(walls["a process per core"])
    print(f"# best wall: one process {one} s, a process per core {many} s, ratio {many / one:.2f}")


if __name__ == "__main__":
    main()
