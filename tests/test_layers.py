"""The layers of docs/layout.md, kept: the simulation core imports none of the application's
libraries (pandas, pyarrow, matplotlib, tqdm) nor the tuner's (optax), so that a user of
``hexajax.simulate`` pays for none of them and the core stays a library of pure functions."""

from __future__ import annotations

import json
import os
import pkgutil
import subprocess
import sys
from pathlib import Path

import hexajax.control
import hexajax.kernel
import hexajax.px4

ROOT = Path(__file__).resolve().parents[1]
CORE = [
    "hexajax",
    *(
        f"hexajax.{m}"
        for m in (
            "vehicle layout dynamics integrators rotation vec numerics faults fault_sets wind "
            "filters boxqp allocation sensors fusion scenario metrics step rollout sharding "
            "pytree tunable handling analysis fields modes errors"
        ).split()
    ),
    *(m.name for m in pkgutil.iter_modules(hexajax.control.__path__, "hexajax.control.")),
    *(m.name for m in pkgutil.iter_modules(hexajax.px4.__path__, "hexajax.px4.")),
    *(m.name for m in pkgutil.iter_modules(hexajax.kernel.__path__, "hexajax.kernel.")),
]
APPLICATION = ("pandas", "pyarrow", "matplotlib", "tqdm", "optax")


def test_the_core_imports_no_application_library():
    code = (
        "import importlib, json, sys\n"
        f"for m in {CORE!r}: importlib.import_module(m)\n"
        f"print(json.dumps([m for m in {APPLICATION!r} if m in sys.modules]))\n"
    )
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=env, check=True
    )
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []
