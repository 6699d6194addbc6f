"""One process of a multi-process sweep on this machine (tests/test_sweep.py starts two):

    python tests/multiprocess_sweep.py N_PROCESSES PROCESS_ID PORT OUT CONFIG_JSON [--resume]

jax.distributed on localhost with gloo CPU collectives, one XLA CPU device per process.
"""

import json
import sys

import jax

jax.config.update("jax_cpu_collectives_implementation", "gloo")
jax.config.update("jax_enable_x64", True)
n, pid, port, out, cfg_json = sys.argv[1:6]
jax.distributed.initialize(coordinator_address=f"127.0.0.1:{port}", num_processes=int(n),
                           process_id=int(pid))  # fmt: skip

from hexajax.sweep import config, runner  # noqa: E402

assert jax.process_count() == int(n) and jax.device_count() == int(n), jax.devices()
print("ready", flush=True)
frame = runner.run(config.build(json.loads(cfg_json)), out, resume="--resume" in sys.argv,
                   progress=False)  # fmt: skip
if frame is not None:
    frame.to_parquet(f"{out}.parquet")
