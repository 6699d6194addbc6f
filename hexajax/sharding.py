"""The ensemble (member) axis sharded over every JAX device, one host or many.

The same code runs on one CPU, several CPU devices (``XLA_FLAGS=--xla_force_host_platform_
device_count=N``), one or several GPUs, and several hosts after ``jax.distributed.initialize()``:
a 1-D mesh over ``jax.devices()`` and a ``NamedSharding`` of the leading axis. The computation
follows its inputs' sharding, so nothing in the simulator changes. Every process builds the
same host arrays (the sweep plan is deterministic) and contributes only its own shards.
"""

from __future__ import annotations

import os

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

AXIS = "members"
HOST_DEVICES_FLAG = "--xla_force_host_platform_device_count"


def with_host_devices(xla_flags: str, n: int) -> str:
    """``xla_flags`` with the XLA CPU device count set to ``n`` (other flags kept). Takes effect
    only in a process whose jax backend has not started yet."""
    kept = [f for f in xla_flags.split() if not f.startswith(HOST_DEVICES_FLAG)]
    return " ".join(kept + [f"{HOST_DEVICES_FLAG}={n}"])


def host_devices_env(n: int) -> dict:
    """Environment for a child process on the CPU platform with ``n`` XLA devices."""
    flags = with_host_devices(os.environ.get("XLA_FLAGS", ""), n)
    return dict(os.environ, JAX_PLATFORMS="cpu", XLA_FLAGS=flags)


def member_sharding(devices=None) -> NamedSharding:
    devices = jax.devices() if devices is None else devices
    return NamedSharding(Mesh(np.array(devices), (AXIS,)), PartitionSpec(AXIS))


def device_count() -> int:
    return jax.device_count()


def member_devices() -> int:
    """Devices a tuning or certification ensemble is sharded over: all of them when several
    processes share the job (each must hold its part), else 1. In one process, sharding over
    the two XLA host devices of a 2-core machine measured ×3 slower at 20 members and within
    15 % at 64 (experiments/benchmarks/ensemble_size.py, docs/robust_tuning.md): no clear gain
    for a shape constraint on every split, so one process keeps its members on one device."""
    return jax.device_count() if jax.process_count() > 1 else 1


def shard_members(tree, sharding: NamedSharding | None = None):
    """Place every leaf (leading axis = members, a multiple of the device count) across the
    mesh. Multi-process: each process supplies the shards of its own devices."""
    sharding = sharding or member_sharding()
    if jax.process_count() == 1:
        return jax.device_put(tree, sharding)

    def place(x):
        x = np.asarray(x)
        return jax.make_array_from_callback(x.shape, sharding, lambda index: x[index])

    return jax.tree.map(place, tree)


def gather(tree):
    """Host NumPy copies of (possibly multi-process) sharded arrays."""
    if jax.process_count() == 1:
        return jax.tree.map(np.asarray, tree)
    from jax.experimental import multihost_utils

    return jax.tree.map(np.asarray, multihost_utils.process_allgather(tree, tiled=True))
