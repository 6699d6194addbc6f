"""Sweep throughput on 1 vs N forced host CPU devices, measured side by side.

    python experiments/bench_sweep.py [--devices 2] [--preset quick] [--repeats 3]

Runs the same sweep (the quick preset by default) in fresh subprocesses with
``--xla_force_host_platform_device_count`` = 1 and = N, alternating, twice per process: "cold"
(compile included) and "warm" (the compiled functions reused), and prints the median wall times
and their ratios. Only the code path differs by the device count: the ensemble axis
of every chunk is sharded over ``jax.devices()`` (``hexajax.sharding``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

from hexajax.sharding import host_devices_env

CHILD = """
import json, sys, time
from hexajax.sweep import config, runner
import jax
cfg = config.build({"chunk_size": int(sys.argv[3])}, preset=sys.argv[1])
walls = []
for out in ("cold", "warm"):  # the second run reuses the compiled functions
    start = time.perf_counter()
    runner.run(cfg, sys.argv[2] + out, progress=False, force=True)
    walls.append(time.perf_counter() - start)
print(json.dumps(dict(devices=jax.device_count(), members=cfg.size, cold_s=walls[0],
                      warm_s=walls[1])))
"""


def run_once(devices: int, preset: str, chunk: int) -> dict:
    env = host_devices_env(devices)
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run(
            [sys.executable, "-c", CHILD, preset, os.path.join(tmp, "s"), str(chunk)],
            env=env,
            check=True,
            capture_output=True,
            text=True,
        )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--devices", type=int, default=2)
    p.add_argument("--preset", default="quick")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--chunk-size", type=int, default=0, help="members per call (0: automatic)")
    args = p.parse_args()
    runs = {1: [], args.devices: []}
    for _ in range(args.repeats):
        for d in runs:
            r = run_once(d, args.preset, args.chunk_size)
            runs[d].append(r)
            print(
                f"devices {r['devices']}: {r['members']} members, cold {r['cold_s']:.2f} s, "
                f"warm {r['warm_s']:.2f} s",
                flush=True,
            )
    for phase in ("cold", "warm"):
        one = statistics.median(r[f"{phase}_s"] for r in runs[1])
        many = statistics.median(r[f"{phase}_s"] for r in runs[args.devices])
        print(
            f"{phase}: median 1 device {one:.2f} s, {args.devices} devices {many:.2f} s, "
            f"speed-up {one / many:.2f}x ({os.cpu_count()} cores)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
