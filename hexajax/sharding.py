"""The ensemble (member) axis sharded over every JAX device, one host or many.

The same code runs on one CPU, several CPU devices (``XLA_FLAGS=--xla_force_host_platform_
device_count=N``), one or several GPUs, and several hosts after ``jax.distributed.initialize()``:
a 1-D mesh over ``jax.devices()`` and a ``NamedSharding`` of the leading axis. The computation
follows its inputs' sharding, so nothing in the simulator changes. Every process builds the
same host arrays (the sweep plan is deterministic) and contributes only its own shards.
"""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

AXIS = "members"


def member_sharding(devices=None) -> NamedSharding:
    devices = jax.devices() if devices is None else devices
    return NamedSharding(Mesh(np.array(devices), (AXIS,)), PartitionSpec(AXIS))


def device_count() -> int:
    return jax.device_count()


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
