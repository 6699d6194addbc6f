"""Start one process of a local multi-process job (tests/multiprocess_*.py): jax.distributed on
localhost with gloo CPU collectives, float64, one XLA CPU device per process.

    N_PROCESSES PROCESS_ID PORT OUT CONFIG_JSON [flags] are the driver's arguments.
"""

import json
import sys

import jax


def free_port() -> int:
    """A TCP port on localhost that nothing listens on now (for the job's coordinator)."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def initialize() -> tuple[str, dict]:
    """Join the job named by ``sys.argv``; (OUT, the parsed config)."""
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.config.update("jax_enable_x64", True)
    n, pid, port, out, cfg_json = sys.argv[1:6]
    jax.distributed.initialize(
        coordinator_address=f"127.0.0.1:{port}", num_processes=int(n), process_id=int(pid)
    )
    assert jax.process_count() == int(n) and jax.device_count() == int(n), jax.devices()
    return out, json.loads(cfg_json)
