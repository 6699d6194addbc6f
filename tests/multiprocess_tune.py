"""One process of a multi-process tune and certification on this machine
(tests/test_multiprocess_tune.py starts two):

    python tests/multiprocess_tune.py N_PROCESSES PROCESS_ID PORT OUT CONFIG_JSON

jax.distributed on localhost with gloo CPU collectives, one XLA CPU device per process. Process
0 writes the tune into OUT and the certificate's member costs into OUT.cert.json.
"""

import json

import jax
from distributed import initialize  # tests/ is on sys.path: this file is run as a script

out, raw = initialize()

from jax.experimental import multihost_utils  # noqa: E402

from hexajax import gains_file  # noqa: E402
from hexajax.control import make  # noqa: E402
from tuning import certify, config, run  # noqa: E402

cfg = config.build(raw)
run.tune(cfg, out, progress=False)
multihost_utils.sync_global_devices("tuned")  # process 0 has written gains.json
tuned = gains_file.read(f"{out}/gains.json", make(cfg.kind, vehicle=cfg.vehicle))
cert = certify.certify(
    tuned, cfg.vehicle, cfg.envelope.envelope, n=4, seed=1, flight=cfg.flight.shared()
)
if jax.process_index() == 0:
    with open(f"{out}.cert.json", "w") as f:
        json.dump(cert.table[["cost", "crashed"]].to_dict("list"), f)
