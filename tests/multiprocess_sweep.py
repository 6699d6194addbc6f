"""One process of a multi-process sweep on this machine (tests/test_sweep.py starts two):

    python tests/multiprocess_sweep.py N_PROCESSES PROCESS_ID PORT OUT CONFIG_JSON [--resume]

jax.distributed on localhost with gloo CPU collectives, one XLA CPU device per process.
"""

import sys

from distributed import initialize  # tests/ is on sys.path: this file is run as a script

out, cfg = initialize()

from hexajax.sweep import config, runner  # noqa: E402

print("ready", flush=True)
frame = runner.run(config.build(cfg), out, resume="--resume" in sys.argv, progress=False)
if frame is not None:
    frame.to_parquet(f"{out}.parquet")
