"""Issue 33, lever 1: does a member count off a power of two run faster per member?

The paper flight (10 s, 1,000 steps, TDC, shear + gust + Dryden) over N members, one XLA CPU
device, float32: the forward pass (``simulate_ensemble``) and the reverse-mode gradient of the
mean tracking cost w.r.t. the six TDC gains (200 steps), at each N of ``--pairs`` (a power of
two and the count just above it), compiled first, then timed in alternating rounds; the
median member-steps/s of each and the ratio (padded / power of two) per member.

    python experiments/benchmarks/padding.py [--pairs 256:264 1024:1040] [--rounds 5]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

from timing import cpu_model  # this folder is on sys.path when run as a script


def _setup(n: int, steps_s: float):
    import jax
    import jax.numpy as jnp
    import numpy as np

    import hexajax as hj

    vehicle = hj.VehicleParams.default()
    tdc = hj.TDC.paper(vehicle)
    scenario = hj.Scenario.paper(vehicle, duration=steps_s)
    batch = hj.stack([scenario] * n)
    keys = jnp.asarray(np.asarray(jax.random.split(jax.random.PRNGKey(0), n)))
    return vehicle, tdc, batch, keys


def forward(n: int):
    import jax

    import hexajax as hj

    vehicle, tdc, batch, keys = _setup(n, 10.0)

    def run():
        jax.block_until_ready(hj.simulate_ensemble(vehicle, tdc, batch, keys))

    return run, n * 1000


def gradient(n: int):
    import dataclasses

    import jax
    import jax.numpy as jnp

    import hexajax as hj

    vehicle, tdc, batch, keys = _setup(n, 2.0)

    def cost(gains):
        m = hj.simulate_ensemble(vehicle, dataclasses.replace(tdc, gains=gains), batch, keys)
        return jnp.mean(m.tracking_cost_deg2s[:, 0])

    grad = jax.jit(jax.grad(cost))

    def run():
        jax.block_until_ready(grad(tdc.gains))

    return run, n * 200


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--pairs", nargs="+", default=["256:264", "1024:1040"])
    p.add_argument("--rounds", type=int, default=5)
    args = p.parse_args()
    import jax

    rows = []
    for kind, make in (("forward", forward), ("gradient", gradient)):
        for pair in args.pairs:
            sizes = [int(x) for x in pair.split(":")]
            runs = {n: make(n) for n in sizes}
            for run, _ in runs.values():
                run()  # compile and warm up
            times = {n: [] for n in sizes}
            for _ in range(args.rounds):  # alternating: the machine's noise hits both
                for n, (run, _) in runs.items():
                    start = time.perf_counter()
                    run()
                    times[n].append(time.perf_counter() - start)
            rates = {n: runs[n][1] / statistics.median(times[n]) for n in sizes}
            row = dict(kind=kind, sizes=sizes, member_steps_per_s=rates)
            row["ratio_per_member"] = rates[sizes[1]] / rates[sizes[0]]
            rows.append(row)
            print(
                f"{kind:8s} N={sizes[0]:5d}: {rates[sizes[0]]:.3g}  N={sizes[1]:5d}: "
                f"{rates[sizes[1]]:.3g} member-steps/s  ratio {row['ratio_per_member']:.2f}",
                flush=True,
            )
    print(json.dumps(dict(cpu=cpu_model(), devices=jax.device_count(), rows=rows)))


if __name__ == "__main__":
    main()
