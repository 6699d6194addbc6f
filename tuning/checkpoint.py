"""Checkpoints without pickle: arrays in ``state.npz``, everything else in ``meta.json``.

Both files are written to temporary names and moved into place (npz first), and each carries
the step it belongs to, so a run killed while saving leaves the previous checkpoint readable
and a mismatched pair is detected instead of being resumed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from hexajax.io import replace_atomically, write_text

STATE, META = "state.npz", "meta.json"


def save(directory: Path, state: dict, meta: dict) -> None:
    """``state``: str → array or number; ``meta``: JSON-serialisable, with an int ``step``."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    arrays = {k: np.asarray(v) for k, v in state.items()}
    arrays["__step__"] = np.asarray(meta["step"])

    def write_npz(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)

    replace_atomically(directory / STATE, write_npz)
    write_text(json.dumps(meta, indent=1), directory / META)


def exists(directory: Path) -> bool:
    return (Path(directory) / META).exists() and (Path(directory) / STATE).exists()


def load(directory: Path) -> tuple[dict, dict]:
    """(state, meta); numbers of the state come back as 0-d arrays of their saved dtype."""
    directory = Path(directory)
    meta = json.loads((directory / META).read_text())
    with np.load(directory / STATE, allow_pickle=False) as data:
        state = {k: data[k] for k in data.files}
    step = int(state.pop("__step__"))
    if step != meta["step"]:
        raise ValueError(f"checkpoint in {directory}: state is of step {step}, "
                         f"meta of step {meta['step']}")  # fmt: skip
    return state, meta
