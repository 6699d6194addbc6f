"""Closed-loop throughput of the paper scenario (TDC, shear + gust + Dryden, metrics streamed).

Prints member-steps per second at several ensemble sizes, and the compile time, on the CPU.

    python experiments/bench_rollout.py                  # one XLA host device
    python experiments/bench_rollout.py --host-devices 2 # ensemble axis sharded over 2 devices

The ensemble axis is sharded with ``jax.sharding`` over all devices (forced host devices here);
the simulation code is the same in both cases.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default="1,64,1024,4096", help="ensemble sizes N")
    p.add_argument("--duration", type=float, default=10.0, help="simulated seconds per member")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--host-devices", type=int, default=1, help="force this many XLA CPU devices")
    args = p.parse_args()
    if args.host_devices > 1:
        os.environ["XLA_FLAGS"] = (
            os.environ.get("XLA_FLAGS", "")
            + f" --xla_force_host_platform_device_count={args.host_devices}"
        )
    import jax
    import numpy as np
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    import hexajax as hj

    devices = jax.devices()
    mesh = Mesh(np.array(devices), ("members",))
    sharding = NamedSharding(mesh, PartitionSpec("members"))
    vehicle = hj.VehicleParams.default()
    scenario = hj.Scenario.paper(vehicle, duration=args.duration)
    controller = hj.TDC.paper(vehicle)
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"{len(devices)} {devices[0].platform} device(s), jax {jax.__version__}, "
          f"float32, {scenario.n_steps} steps of {scenario.dt} s per member")  # fmt: skip
    print(f"{'N':>6} {'compile_s':>10} {'run_s':>8} {'member_steps_per_s':>20}")
    for n in (int(s) for s in args.sizes.split(",")):
        batch = hj.stack([scenario] * n)
        keys = jax.random.split(jax.random.PRNGKey(0), n)
        if n % len(devices) == 0:
            batch, keys = jax.device_put((batch, keys), sharding)

        def run(batch=batch, keys=keys):
            return jax.block_until_ready(hj.simulate_ensemble(vehicle, controller, batch, keys))

        start = time.perf_counter()
        run()  # compile + first run
        first = time.perf_counter() - start
        times = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            run()
            times.append(time.perf_counter() - start)
        median = statistics.median(times)
        compile_s = first - median
        rate = n * scenario.n_steps / median
        print(f"{n:>6} {compile_s:>10.2f} {median:>8.3f} {rate:>20.3e}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
