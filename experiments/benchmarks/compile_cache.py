"""What the persistent compilation cache saves: the same CLI job twice, with an empty cache and
then with the cache the first run filled (hexajax/compile_cache.py).

Each run is a fresh subprocess; jax's own monitoring events give the time spent tracing,
lowering and compiling (or loading from the cache). Prints one JSON line per run and the
second run's share of the first's compile time.

    python experiments/benchmarks/compile_cache.py [-- tune --preset quick]
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile

CHILD = """
import json, sys, time
from collections import defaultdict
import jax
from jax._src import monitoring
spent = defaultdict(float)
monitoring.register_event_duration_secs_listener(
    lambda name, secs, **kw: spent.__setitem__(name, spent[name] + secs))
from hexajax import cli
from hexajax.cli import main
getattr(cli, "xla_options", cli._one_cpu_device_per_core)()  # as the console script does
start = time.perf_counter()
code = main(sys.argv[1:])
wall = time.perf_counter() - start
keys = {"trace": "/jax/core/compile/jaxpr_trace_duration",
        "lower": "/jax/core/compile/jaxpr_to_mlir_module_duration",
        "compile_or_load": "/jax/core/compile/backend_compile_duration"}
out = {k: round(spent[v], 2) for k, v in keys.items()}
out |= dict(exit=code, wall_s=round(wall, 2), total_compile_s=round(sum(out.values()), 2))
print(json.dumps(out))
"""


def main():
    argv = sys.argv[1:] or ["tune", "--preset", "quick"]
    if argv[0] == "--":
        argv = argv[1:]
    cache = tempfile.mkdtemp(prefix="hexajax-cache-")
    env = {k: v for k, v in os.environ.items() if k != "HEXAJAX_NO_CACHE"}
    env["HEXAJAX_CACHE_DIR"] = cache
    runs = []
    for label in ("first (empty cache)", "second (cache filled)"):
        out = os.path.join(tempfile.mkdtemp(prefix="hexajax-run-"), "run")
        r = subprocess.run(
            [sys.executable, "-c", CHILD, *argv, "--no-progress", "--out", out],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
        runs.append(json.loads(r.stdout.strip().splitlines()[-1]))
        if runs[-1]["exit"] != 0:
            sys.exit(f"the job failed: {r.stderr.strip()[-500:]}")
        print(json.dumps({"run": label, **runs[-1]}), flush=True)
    share = runs[1]["total_compile_s"] / runs[0]["total_compile_s"]
    print(
        f"second run: {share:.0%} of the first run's compile time "
        f"({runs[1]['total_compile_s']:.1f} s vs {runs[0]['total_compile_s']:.1f} s); wall "
        f"{runs[1]['wall_s']:.1f} s vs {runs[0]['wall_s']:.1f} s"
    )


if __name__ == "__main__":
    main()
