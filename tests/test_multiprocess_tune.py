"""``tune`` and ``certify`` on two processes (jax.distributed, localhost, gloo) equal one.

The members of every split are sharded over the two processes' devices; the search runs in
lockstep and process 0 alone writes the run. Float64; tiny sizes (every compile counts).
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
from distributed import free_port  # tests/ is on sys.path (pytest rootdir)

from hexajax import gains_file
from hexajax.control import make
from tuning import certify, config, run

CFG = {
    "flight": {"duration": 2.0},
    "envelope": {
        "faults": ["F1:3", "F2:1:0.5"],
        "sensors": ["ideal"],
        "onset_s": [0.8, 1.0],
        "train": 2,
        "validation": 2,
        "test": 2,
        "corners": False,
    },
    "optimizer": {"iterations": 2, "eval_every": 1},
    "certify_members": 2,
}


def test_two_processes_tune_and_certify_as_one(tmp_path):
    root = Path(__file__).resolve().parents[1]
    env = dict(
        os.environ, JAX_PLATFORMS="cpu", XLA_FLAGS="--xla_force_host_platform_device_count=1"
    )
    out, port = tmp_path / "mp", free_port()
    argv = [sys.executable, str(root / "tests" / "multiprocess_tune.py"), "2"]
    procs = [
        subprocess.Popen(
            [*argv, str(i), str(port), str(out), json.dumps(CFG)],
            env=env,
            cwd=root,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(2)
    ]
    cfg = config.build(CFG)
    one = run.tune(cfg, tmp_path / "one", progress=False)  # meanwhile, in this process
    for p in procs:
        _, err = p.communicate(timeout=1800)  # a hang guard (324 s on a 2-core AMD EPYC)
        assert p.returncode == 0, err[-3000:]
    two = json.loads((out / "summary.json").read_text())
    for key in ("baseline", "tuned"):
        for split in ("train_cost", "val_cost", "test_cost"):
            np.testing.assert_allclose(two[key][split], one[key][split], rtol=1e-9)
    # The search itself ran in lockstep: every step's training cost and the last point agree.
    h1, h2 = (pd.read_csv(d / "history.csv") for d in (tmp_path / "one", out))
    np.testing.assert_allclose(h2["train_cost"], h1["train_cost"], rtol=1e-9)
    z1, z2 = (
        np.load(d / run.CHECKPOINT_DIR / "state.npz")["search.z"] for d in (tmp_path / "one", out)
    )
    np.testing.assert_allclose(z2, z1, rtol=1e-9, atol=1e-12)
    base = make(cfg.kind, vehicle=cfg.vehicle)
    cert = certify.certify(
        gains_file.read(out / "gains.json", base),
        cfg.vehicle,
        cfg.envelope.envelope,
        n=4,
        seed=1,
        flight=cfg.flight.shared(),
    )
    shared = json.loads(out.with_suffix(".cert.json").read_text())
    np.testing.assert_allclose(shared["cost"], cert.table["cost"], rtol=1e-9)
    assert shared["crashed"] == list(cert.table["crashed"])
