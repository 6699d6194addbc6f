"""Issue 33: closed-loop ensemble throughput of hexajax against crazyflow, in the same run.

crazyflow 0.4.0 runs in its own venv (it pins its own jax; ``.venv-peers``, built as
scripts/test_peers.sh builds it): ``Sim(n_worlds=N, n_drones=1)``, the cf21B_500 drone, its
default physics (``first_principles``: rotor dynamics, explicit Euler at 500 Hz) with its
Mellinger attitude controller and force/torque-to-RPM mixer in the loop at 500 Hz (``--peer-control
state`` puts the Mellinger position controller at 100 Hz in front of them), a fixed setpoint
(hover thrust, 0.05 rad roll, from 1 m up), ``sim.step(--steps)`` jitted (one ``lax.scan``),
float32, no collisions or rendering in the loop; one member-step is one physics step of one
world. hexajax: the paper flight of run_all.py's kernel part, measured by its own child process
(10 s, 1,000 steps of RK4 at 100 Hz, TDC + allocation, shear + gust + Dryden, streamed metrics,
float32), on XLA (one device; one per core) and on the fused kernel (one device, a thread per
core). crazyflow also runs sharded over one device per core (its ``world_mesh``). Each
configuration runs in its own fresh subprocess, in alternating rounds: compiled first, then the
median of ``--repeats`` timed calls (blocked until ready); then the medians over the rounds, and
kernel / best crazyflow in member-steps/s.

    python experiments/benchmarks/crazyflow_peer.py [--members 4096] [--rounds 3] [--steps 5000]
        [--peer-python .venv-peers/bin/python] [--peer-control attitude|state]
        [--peer-integrator euler|rk4]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from timing import cpu_model  # this folder is on sys.path when run as a script

ROOT = Path(__file__).resolve().parents[2]


def crazyflow_child(n: int, steps: int, repeats: int, control: str, integrator: str) -> None:
    """Runs in the peer venv, in a subprocess whose XLA flags fix the device count."""
    from importlib.metadata import version

    import jax
    import jax.numpy as jnp
    from crazyflow.control import Control
    from crazyflow.sim import Sim
    from crazyflow.sim.integration import Integrator
    from crazyflow.sim.sharding import world_mesh

    devices = jax.device_count()
    mesh = world_mesh(jax.devices()) if devices > 1 else None
    sim = Sim(
        n_worlds=n,
        n_drones=1,
        control=Control(control),
        integrator=Integrator(integrator),
        mesh=mesh,
    )
    weight = float(jnp.ravel(sim.data.params.mass)[0]) * 9.81
    if control == "attitude":  # [roll, pitch, yaw, collective thrust (N)]
        cmd = jnp.zeros((n, 1, 4)).at[..., 0].set(0.05).at[..., 3].set(weight)
        sim.attitude_control(cmd)
    else:  # [x, y, z, vx, vy, vz, ax, ay, az, qx, qy, qz, qw, wx, wy, wz]: hover at 1 m
        cmd = jnp.zeros((n, 1, 16)).at[..., 2].set(1.0).at[..., 12].set(1.0)
        sim.state_control(cmd)
    states = sim.data.states
    start_data = sim.data.replace(states=states.replace(pos=states.pos.at[..., 2].set(1.0)))
    if mesh is not None:
        from crazyflow.sim.sharding import shard

        start_data = shard(start_data, mesh)

    def run():
        sim.data = start_data  # every timed call flies the same flight from the same state
        sim.step(steps)
        jax.block_until_ready(sim.data)

    start = time.perf_counter()
    run()
    first = time.perf_counter() - start
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    median = statistics.median(times)
    z = float(jnp.mean(sim.data.states.pos[..., 2]))
    if not jnp.all(jnp.isfinite(sim.data.states.pos)):
        sys.exit("crazyflow: the flight diverged (non-finite positions)")
    row = dict(
        n=n,
        steps=steps,
        devices=devices,
        worlds_on_devices=len(sim.data.states.pos.sharding.device_set),
        crazyflow=version("crazyflow"),
        jax=jax.__version__,
        drone=str(sim.drone),
        dynamics=str(sim.dynamics),
        integrator=str(sim.integrator),
        control=control,
        physics_hz=sim.freq,
        control_hz=sim.control_freq,
        mean_final_z_m=round(z, 3),
        run_s=median,
        compile_s=first - median,
        member_steps_per_s=n * steps / median,
    )
    print(json.dumps(row))


def _crazyflow(python, n, steps, repeats, control, integrator, devices):
    from hexajax.sharding import host_devices_env

    env = host_devices_env(devices)
    env.pop("PYTHONPATH", None)  # the peer venv has its own packages
    cmd = [python, __file__, "--crazyflow-child", n, steps, repeats, control, integrator]
    out = subprocess.run(  # in the temporary folder, where MuJoCo writes its MUJOCO_LOG.TXT
        list(map(str, cmd)),
        env=env,
        cwd=tempfile.gettempdir(),
        capture_output=True,
        text=True,
        check=False,
    )
    lines = out.stdout.strip().splitlines()
    if out.returncode or not lines or not lines[-1].startswith("{"):
        sys.exit(f"the crazyflow child failed: {out.stderr.strip()[-1500:]}")
    return json.loads(lines[-1])


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] == "--crazyflow-child":
        n, steps, repeats = map(int, sys.argv[2:5])
        crazyflow_child(n, steps, repeats, *sys.argv[5:7])
        return 0
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--members", type=int, default=4096, help="ensemble size N (both sides)")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--repeats", type=int, default=3, help="timed calls per subprocess")
    p.add_argument(
        "--steps",
        type=int,
        default=5000,
        help="crazyflow physics steps per timed call (default: 10 s at 500 Hz, hexajax's paper "
        "flight is 10 s, 1,000 steps at 100 Hz, as run_all.py measures it)",
    )
    p.add_argument("--peer-python", default=str(ROOT / ".venv-peers/bin/python"))
    p.add_argument("--peer-control", choices=("attitude", "state"), default="attitude")
    p.add_argument("--peer-integrator", choices=("euler", "rk4"), default="euler")
    args = p.parse_args()
    if not Path(args.peer_python).exists():
        sys.exit(f"no {args.peer_python}: build the peer venv as scripts/test_peers.sh does")
    import run_all  # this folder is on sys.path when run as a script

    affinity = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    n, cores = args.members, len(affinity) if affinity else os.cpu_count() or 1
    multi = [cores] if cores > 1 and n % cores == 0 else []
    peer = (args.peer_python, n, args.steps, args.repeats, args.peer_control, args.peer_integrator)
    print(f"# {cpu_model()}, {cores} cores; N = {n}, {args.rounds} rounds", flush=True)
    with tempfile.TemporaryDirectory() as cache:  # the kernel's shared object is built once
        variants = {"crazyflow": lambda: _crazyflow(*peer, devices=1)}
        variants |= {f"crazyflow {d} dev": lambda d=d: _crazyflow(*peer, devices=d) for d in multi}

        def hexajax(backend, devices=1):
            return lambda: run_all._throughput(
                [n], "float32", devices, args.repeats, backend=backend, cache=cache
            )[0]

        variants["xla"] = hexajax("xla")
        variants |= {f"xla {d} dev": hexajax("xla", d) for d in multi}
        variants["kernel"] = hexajax("kernel")
        rates: dict[str, list[float]] = {name: [] for name in variants}
        rows: dict[str, dict] = {}
        for r in range(args.rounds):  # alternating: the machine's noise hits all alike
            for name, measure in variants.items():
                row = measure()
                rates[name].append(row["member_steps_per_s"])
                rows[name] = row
                print(json.dumps(dict(round=r, variant=name, **row)), flush=True)
    med = {name: statistics.median(v) for name, v in rates.items()}
    # A crazyflow step is 2 ms of flight (one Euler step), a hexajax step 10 ms (one RK4 step):
    # per simulated second of one member, the same work takes 5x fewer hexajax steps.
    step_s = {
        name: 1.0 / row["physics_hz"] if "physics_hz" in row else row["step_s"]
        for name, row in rows.items()
    }
    flown = {name: med[name] * step_s[name] for name in med}
    best = {
        side: max((k for k in med if k.startswith(side)), key=med.__getitem__)
        for side in ("crazyflow", "xla")
    }
    summary = dict(
        cpu=cpu_model(),
        cores=cores,
        n=n,
        rounds=args.rounds,
        median_member_steps_per_s=med,
        median_member_seconds_flown_per_s=flown,
        kernel_over_crazyflow=med["kernel"] / med[best["crazyflow"]],
        best_xla_over_crazyflow=med[best["xla"]] / med[best["crazyflow"]],
        kernel_over_crazyflow_per_flown_second=flown["kernel"] / flown[best["crazyflow"]],
    )
    print(json.dumps(summary))
    print(
        f"# {summary['cpu']}, N = {n}, medians of {args.rounds} rounds: crazyflow "
        f"{med[best['crazyflow']]:.3g} member-steps/s ({best['crazyflow']}), hexajax xla "
        f"{med[best['xla']]:.3g} ({best['xla']}), kernel {med['kernel']:.3g}; "
        f"kernel/crazyflow {summary['kernel_over_crazyflow']:.2f} per step, "
        f"{summary['kernel_over_crazyflow_per_flown_second']:.2f} per second flown"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
