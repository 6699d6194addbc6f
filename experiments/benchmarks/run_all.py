"""hexajax benchmark suite: one command, a table, ``bench.json`` and ``bench.png``.

    python experiments/benchmarks/run_all.py [--out runs/bench] [--quick]

1. Closed-loop throughput (paper scenario: RK4, shear + gust + Dryden, TDC, allocation, streamed
   metrics; 1,000 steps per member) vs N, float32 and float64, on one XLA device and sharded
   over all host devices (one per core, forced with XLA_FLAGS) — each configuration in its own
   subprocess, median of repeats.
2. Compile time of ``simulate`` (one paper flight) and of the tuning loss + gradient.
3. Gradient cost: value-and-grad w.r.t. the six TDC gains, reverse and forward mode, divided by
   the forward time (N = 256, 5,000 steps); peak temporary memory of the reverse pass with and
   without block checkpointing (XLA's compiled memory analysis, N = 1,024, 5,000 steps).
4. The NumPy float64 reference (``numpy_reference.py``): per-member Python loop and batched over
   N, against hexajax (one device, and sharded over all host devices) on the same calm-air
   closed loop, in the same run.
5. Sensors: the closed loop of 1. with the `typical` sensor model (IMU noise, estimator,
   latency) against `ideal` (the true state), float32, one device, alternating fresh
   subprocesses, median of the rounds; the ratio typical / ideal.
6. Features: the closed loop of 1. with the constrained allocator (`tdc+wls`) and with fault
   detection and the fault-aware allocator (`tdc+fdi`, docs/fault_tolerance.md) against the
   paper's `tdc`, float32, one device, alternating fresh subprocesses; the ratios to `tdc`.
7. Kernel: the closed loop of 1. (float32) on XLA (one device, and one per core) against the
   fused-step kernel (hexajax/kernel, one device, a thread per core), and `tdc+fdi` with
   typical sensing on XLA and on the kernel; alternating fresh subprocesses, medians.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

from timing import cpu_model  # this folder is on sys.path when run as a script

HERE = Path(__file__).resolve().parent
PARTS = (
    "throughput",
    "compile",
    "gradient",
    "reverse_memory",
    "numpy_reference",
    "sensors",
    "features",
    "kernel",
)


def _timed(fn, repeats):
    fn()  # compile + warm up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def throughput_child(sizes, dtype, repeats, sensors="ideal", controller="tdc"):
    """Runs inside a subprocess whose XLA flags fix the device count."""
    import jax

    if dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    import numpy as np

    import hexajax as hj
    from hexajax import sharding

    vehicle = hj.VehicleParams.default()
    scenario = hj.Scenario.paper(vehicle, duration=10.0)
    if sensors != "ideal":
        import dataclasses

        scenario = dataclasses.replace(scenario, sensors=hj.Sensors.preset(sensors))
    controller_spec, controller = controller, hj.control.make(controller, vehicle=vehicle)
    rows = []
    for n in sizes:
        batch = hj.stack([scenario] * n)
        keys = np.asarray(jax.random.split(jax.random.PRNGKey(0), n))
        if n % jax.device_count() == 0 and jax.device_count() > 1:
            batch, keys = sharding.shard_members((batch, keys))

        def run(batch=batch, keys=keys):
            jax.block_until_ready(hj.simulate_ensemble(vehicle, controller, batch, keys))

        start = time.perf_counter()
        run()
        first = time.perf_counter() - start
        median = _timed(run, repeats)
        rows.append(
            dict(
                n=n,
                dtype=dtype,
                devices=jax.device_count(),
                sensors=sensors,
                controller=controller_spec,
                run_s=median,
                compile_s=first - median,
                member_steps_per_s=n * scenario.n_steps / median,
                step_s=float(scenario.dt),
            )
        )
    print(json.dumps(rows))


def run_child(args, devices, source_tree=None, backend=None, cache=None):
    """The last stdout line, as JSON, of ``python run_all.py ARGS`` in a fresh process with
    ``devices`` XLA CPU devices (and ``hexajax`` imported from ``source_tree``, flights on
    ``backend``, JAX's compilation cache in ``cache``, where given)."""
    from hexajax.sharding import host_devices_env  # here: a child may import an older hexajax

    env = host_devices_env(devices)
    if source_tree is not None:
        env["PYTHONPATH"] = str(source_tree)
    if backend is not None:
        env["HEXAJAX_BACKEND"] = backend
    if cache is not None:  # the kernel's shared object is compiled once, beside it
        env["JAX_COMPILATION_CACHE_DIR"] = str(cache)
    cmd = [sys.executable, __file__, *map(str, args)]
    out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _throughput(
    sizes, dtype, devices, repeats, source_tree=None, sensors="ideal", controller=None, **child
):
    extra = [sensors] + ([controller] if controller else [])
    return run_child(
        ["--child", dtype, ",".join(map(str, sizes)), repeats, *extra],
        devices,
        source_tree,
        **child,
    )


def _alternating(variants: dict, sizes, rounds, repeats) -> list[dict]:
    """{variant: median member-steps/s} per N, each variant (``_throughput`` keyword arguments;
    one device unless ``devices`` is given) in its own fresh subprocess, alternating over the
    rounds (float32)."""
    runs = {name: [] for name in variants}
    for _ in range(rounds):
        for name, kwargs in variants.items():
            kwargs = dict(kwargs)
            devices = kwargs.pop("devices", 1)
            runs[name].append(_throughput(sizes, "float32", devices, repeats, **kwargs))
    return [
        {
            name: statistics.median(r[i]["member_steps_per_s"] for r in rs)
            for name, rs in runs.items()
        }
        for i in range(len(sizes))
    ]


def feature_throughput(
    sizes=(1024, 4096), rounds=3, repeats=3, specs=("tdc", "tdc+wls", "tdc+fdi")
):
    """Member-steps/s of each controller spec (ideal sensing); medians over the rounds and the
    ratio to the first spec."""
    meds = _alternating({s: dict(controller=s) for s in specs}, sizes, rounds, repeats)
    return [
        dict(n=n, **med, **{f"{s}/{specs[0]}": med[s] / med[specs[0]] for s in specs[1:]})
        for n, med in zip(sizes, meds)
    ]


def sensor_throughput(sizes=(1024, 4096), rounds=3, repeats=3):
    """Member-steps/s with `ideal` and `typical` sensors; medians over the rounds and their
    ratio per N."""
    meds = _alternating({p: dict(sensors=p) for p in ("ideal", "typical")}, sizes, rounds, repeats)
    return [
        dict(n=n, ideal=m["ideal"], typical=m["typical"], ratio=m["typical"] / m["ideal"])
        for n, m in zip(sizes, meds)
    ]


def kernel_throughput(sizes=(1024, 4096), rounds=3, repeats=3):
    """Member-steps/s of the paper flight on XLA (one device; one per core) and on the fused
    kernel, and of tdc+fdi with typical sensing on both; medians over alternating rounds."""
    import tempfile

    cores = os.cpu_count() or 1
    with tempfile.TemporaryDirectory() as cache:
        variants = {
            "xla": dict(backend="xla", cache=cache),
            f"xla {cores} dev": dict(backend="xla", cache=cache, devices=cores),
            "kernel": dict(backend="kernel", cache=cache),
            "xla tdc+fdi typical": dict(
                backend="xla", cache=cache, sensors="typical", controller="tdc+fdi"
            ),
            "kernel tdc+fdi typical": dict(
                backend="kernel", cache=cache, sensors="typical", controller="tdc+fdi"
            ),
        }
        meds = _alternating(variants, sizes, rounds, repeats)
    return [
        dict(
            n=n,
            **med,
            kernel_over_xla=med["kernel"] / med["xla"],
            kernel_over_best_xla=med["kernel"] / max(med["xla"], med[f"xla {cores} dev"]),
            typical_fdi_over_plain_kernel=med["kernel tdc+fdi typical"] / med["kernel"],
        )
        for n, med in zip(sizes, meds)
    ]


def compile_times():
    import jax

    import hexajax as hj
    from tuning import config, run

    vehicle = hj.VehicleParams.default()
    start = time.perf_counter()
    key = jax.random.PRNGKey(0)
    jax.block_until_ready(
        hj.simulate(vehicle, hj.TDC.paper(vehicle), hj.Scenario.paper(vehicle), key)
    )
    simulate_s = time.perf_counter() - start
    problem = run.setup(config.build(preset="quick"))
    obj = problem.objectives["train"]
    out = dict(simulate_s=simulate_s)
    for mode in ("reverse", "forward"):
        start = time.perf_counter()
        jax.block_until_ready(obj.value_and_grad(problem.z0, mode))
        out[f"tuning_loss_grad_{mode}_s"] = time.perf_counter() - start
    return out


def _gradient_problem(n, steps, remat):
    import dataclasses

    import hexajax as hj
    from tuning.ensemble import Ensemble
    from tuning.objective import Objective
    from tuning.params import GainSpace

    vehicle = hj.VehicleParams.default()
    duration = steps * 0.01
    scenario = hj.Scenario.hover(
        vehicle,
        duration=duration,
        faults=hj.Faults.make([dict(motor=3, onset=duration / 3)]),
        wind=hj.Wind.paper(),
    )
    scenario = dataclasses.replace(scenario, window_edges=[0.0, duration / 3, duration])
    import jax
    import numpy as np
    import pandas as pd

    keys = np.asarray(jax.random.split(jax.random.PRNGKey(0), n))
    ens = Ensemble(hj.stack([scenario] * n), keys, pd.DataFrame(index=range(n)))
    space = GainSpace.for_vehicle(vehicle)
    obj = Objective(space, hj.TDC.paper(vehicle), vehicle, ens, remat=remat)
    return obj, space.from_gains(obj.controller.gains)


def gradient_cost(n=256, steps=5000, repeats=3):
    import jax

    obj, z = _gradient_problem(n, steps, remat=True)
    forward = _timed(lambda: jax.block_until_ready(obj.evaluate(z)[0]), repeats)
    out = dict(n=n, steps=steps, evaluate_s=forward)
    for mode in ("reverse", "forward"):
        t = _timed(lambda mode=mode: jax.block_until_ready(obj.value_and_grad(z, mode)), repeats)
        out[f"{mode}_mode_grad_s"] = t
        out[f"{mode}_mode_over_evaluate"] = t / forward
    return out


def reverse_memory(n=1024, steps=5000):
    """Temporary bytes of the compiled reverse pass (XLA memory analysis; nothing is run)."""
    import jax

    from tuning import objective

    out = {}
    for remat in (True, False):
        obj, z = _gradient_problem(n, steps, remat)
        compiled = objective._reverse.lower(z, *obj._args(), **obj._static()).compile()
        analysis = compiled.memory_analysis()
        out[f"remat_{remat}_temp_gib"] = analysis.temp_size_in_bytes / 2**30
        del compiled
    jax.clear_caches()
    return dict(n=n, steps=steps, **out)


def _reference_setup(duration):
    """The calm-air closed loop both implementations fly: F1 at 1 s, TDC, step manoeuvre."""
    import numpy as np

    import hexajax as hj
    from hexajax import fault_sets
    from hexajax.scenario import CommandSchedule

    vehicle = hj.VehicleParams.default()
    schedule = CommandSchedule.step_manoeuvre(duration)
    scenario = hj.Scenario(
        commands=schedule,
        faults=fault_sets.to_faults("F1:3", 1.0),
        wind=hj.Wind.calm(),
        initial=hj.initial_state(vehicle, (0, 0, 10.0)),
        window_edges=np.array([0.0, 1.0, duration]),
        duration=duration,
    )
    return vehicle, schedule, scenario


def reference_child(n, duration, repeats):
    """hexajax on the reference loop, in a subprocess whose XLA flags fix the device count."""
    import jax
    import numpy as np

    import hexajax as hj
    from hexajax import sharding

    vehicle, _, scenario = _reference_setup(duration)
    batch = hj.stack([scenario] * n)
    keys = np.asarray(jax.random.split(jax.random.PRNGKey(0), n))
    if jax.device_count() > 1:
        batch, keys = sharding.shard_members((batch, keys))
    controller = hj.TDC.paper(vehicle)
    seconds = _timed(
        lambda: jax.block_until_ready(hj.simulate_ensemble(vehicle, controller, batch, keys)),
        repeats,
    )
    print(json.dumps(dict(devices=jax.device_count(), steps_per_s=n * scenario.n_steps / seconds)))


def numpy_reference(repeats=1, batched_n=1024, duration=2.0, devices=(1,)):
    """Steps/s of the NumPy reference (per-member loop, batched) and of hexajax (float32, on 1
    and on all host devices) on the same calm-air closed loop, in the same run."""
    import importlib.util

    import numpy as np

    import hexajax as hj
    from hexajax import fault_sets

    spec = importlib.util.spec_from_file_location("numpy_reference", HERE / "numpy_reference.py")
    ref = importlib.util.module_from_spec(spec)
    sys.modules["numpy_reference"] = ref
    spec.loader.exec_module(ref)
    vehicle, schedule, _ = _reference_setup(duration)
    times, values = np.asarray(schedule.times), np.asarray(schedule.values)
    p = hj.TDCGains.paper(vehicle)
    gains = ref.Gains(*(np.asarray(getattr(p, k)) for k in ("omega_n", "zeta", "b_hat_inv", "tau")))
    veh = ref.Vehicle.from_hexajax(vehicle)
    faults_one = [dict(e, onset=1.0) for e in fault_sets.parse("F1:3")]
    steps = int(round(duration / 0.01))

    def fly(n):
        def commands(t):
            return np.tile(values[max(np.searchsorted(times, t, side="right") - 1, 0)], (n, 1))

        return ref.simulate(veh, gains, [faults_one] * n, commands, duration)

    loop_members = 4
    start = time.perf_counter()
    for _ in range(loop_members):
        fly(1)
    loop_rate = loop_members * steps / (time.perf_counter() - start)
    batched = _timed(lambda: fly(batched_n), repeats)
    batched_rate = batched_n * steps / batched
    out = dict(
        numpy_loop_steps_per_s=loop_rate,
        numpy_batched_steps_per_s=batched_rate,
        n=batched_n,
        dtype_hexajax="float32",
    )
    for d in devices:
        rate = run_child(["--reference-child", batched_n, duration], d)["steps_per_s"]
        out[f"hexajax_{d}dev_steps_per_s"] = rate
        out[f"speedup_vs_loop_{d}dev"] = rate / loop_rate
        out[f"speedup_vs_batched_{d}dev"] = rate / batched_rate
    return out


def _plot(rows, path):
    from hexajax import plotting

    plt = plotting.plt
    with plt.rc_context(plotting.STYLE):
        fig, ax = plt.subplots(figsize=(5.0, 3.2))
        keys = sorted({(r["dtype"], r["devices"]) for r in rows})
        for dtype, devices in keys:
            sel = [r for r in rows if r["dtype"] == dtype and r["devices"] == devices]
            ax.loglog(
                [r["n"] for r in sel],
                [r["member_steps_per_s"] for r in sel],
                "o-",
                label=f"{dtype}, {devices} device(s)",
            )
        ax.set_xlabel("ensemble size N")
        ax.set_ylabel("member-steps / s")
        ax.legend()
        fig.tight_layout()
    plotting.save(fig, path)


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        throughput_child(
            [int(s) for s in sys.argv[3].split(",")], sys.argv[2], int(sys.argv[4]), *sys.argv[5:7]
        )
        return 0
    if len(sys.argv) > 1 and sys.argv[1] == "--reference-child":
        reference_child(int(sys.argv[2]), float(sys.argv[3]), repeats=9)
        return 0
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="runs/bench")
    p.add_argument("--quick", action="store_true", help="fewer sizes and repeats")
    p.add_argument(
        "--parts",
        default=",".join(PARTS),
        help=f"comma-separated subset of {','.join(PARTS)} (others kept from an "
        "existing bench.json)",
    )
    args = p.parse_args()
    from hexajax.io import write_json

    parts = set(args.parts.split(","))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    previous = out / "bench.json"
    results = json.loads(previous.read_text()) if previous.exists() else {}
    sizes = [1, 256, 4096] if args.quick else [1, 16, 256, 1024, 4096, 16384]
    repeats = 1 if args.quick else 3
    cores = os.cpu_count() or 1
    machine = dict(processor=cpu_model(), cores=cores, python=platform.python_version())
    print(f"machine: {machine['processor']}, {cores} cores, Python {machine['python']}")
    results["machine"] = machine
    if "throughput" in parts:
        rows = []
        for dtype in ("float32", "float64"):
            for devices in sorted({1, cores}):
                part = _throughput(sizes, dtype, devices, repeats)
                rows += part
                for r in part:
                    print(
                        f"throughput {dtype} {devices} dev N={r['n']:>5}: "
                        f"{r['member_steps_per_s']:.3e} member-steps/s",
                        flush=True,
                    )
        results["throughput"] = rows
    steps = 1000 if args.quick else 5000
    jobs = dict(
        compile=compile_times,
        gradient=lambda: gradient_cost(steps=steps),
        reverse_memory=lambda: reverse_memory(steps=steps),
        numpy_reference=lambda: numpy_reference(devices=sorted({1, cores})),
        sensors=lambda: sensor_throughput(rounds=1 if args.quick else 3),
        features=lambda: feature_throughput(rounds=1 if args.quick else 3),
        kernel=lambda: kernel_throughput(rounds=1 if args.quick else 3),
    )
    for name, fn in jobs.items():
        if name in parts:
            results[name] = fn()
            print(name, json.dumps(results[name]), flush=True)
    write_json(results, out / "bench.json")
    rows = results.get("throughput")
    if not rows:  # --parts without throughput, and no earlier bench.json to keep it from
        print(f"wrote {out}/bench.json")
        return 0
    _plot(rows, out / "bench.png")
    best = max(rows, key=lambda r: r["member_steps_per_s"])
    print(
        f"best: {best['member_steps_per_s']:.3e} member-steps/s ({best['dtype']}, N={best['n']},"
        f" {best['devices']} devices); wrote {out}/bench.json, bench.png"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
