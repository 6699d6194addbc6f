"""Checkpoints without pickle: the state pytree's arrays in ``state.npz`` (each named by its
path, ``search.opt_state.0.mu.omega_n``), everything else in ``meta.json``.

Both files are written to temporary names and moved into place (npz first), and each carries
the step it belongs to, so a run killed while saving leaves the previous checkpoint readable
and a mismatched pair is detected instead of being resumed. ``meta.json`` also holds the
SHA-256 of ``state.npz``, and ``load`` checks the state against the arrays a fresh run of the
same config starts from (keys, shapes, dtypes, no NaN): a truncated, edited or foreign file is
one ``ConfigError`` line naming it, never a resumed run with different gains.
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from hexajax import interrupt
from hexajax.errors import ConfigError, OutputError
from hexajax.io import replace_atomically, write_text
from hexajax.userfiles import load_json, read_bytes

STATE, META = "state.npz", "meta.json"
# best_val: a list for a batch job (one per variant, tuning/batch.py)
META_KEYS: dict[str, type | tuple[type, ...]] = {
    "step": int,
    "rollouts": int,
    "wall_s": float,
    "best_val": (float, int, list),
    "history": list,
    "fingerprint": str,
    "method": str,
    "state_sha256": str,
    "meta_sha256": str,
}
INFINITE_OK = ("best_train",)  # +inf until the first population is evaluated


def _part(key) -> str:
    for attr in ("key", "name", "idx"):  # DictKey, GetAttrKey, SequenceKey
        if hasattr(key, attr):
            return str(getattr(key, attr))
    return str(key)


def arrays(state) -> dict[str, np.ndarray]:
    """{path name: array} of a state pytree (dicts, NamedTuples, optax states, numbers)."""
    leaves = jax.tree_util.tree_flatten_with_path(state)[0]
    return {".".join(_part(k) for k in path): np.asarray(v) for path, v in leaves}


def _sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def save(directory: Path, state: dict, meta: dict) -> None:
    """``state``: a pytree of arrays and numbers; ``meta``: JSON-serialisable, with an int
    ``step``."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    named: dict[str, Any] = arrays(state)
    named["__step__"] = np.asarray(meta["step"])

    def write_npz(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, **named)

    with interrupt.critical():  # the pair: an exit at once never leaves one without the other
        replace_atomically(directory / STATE, write_npz)
        meta = dict(meta, state_sha256=_sha256(directory / STATE))
        meta["meta_sha256"] = _meta_digest(meta)
        write_text(json.dumps(meta, indent=1), directory / META)


def _meta_digest(meta: dict) -> str:
    """SHA-256 of meta.json's content (everything but this digest), canonical JSON."""
    body = {k: v for k, v in meta.items() if k != "meta_sha256"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def exists(directory: Path) -> bool:
    return (Path(directory) / META).exists() and (Path(directory) / STATE).exists()


def require(directory: Path) -> None:
    """A whole checkpoint in ``directory``, else one OutputError naming what is missing."""
    directory = Path(directory)
    absent = [name for name in (META, STATE) if not (directory / name).exists()]
    if len(absent) == 2:
        raise OutputError(f"--resume: no checkpoint in {directory}")
    if absent:
        raise OutputError(
            f"--resume: {directory / absent[0]} is missing (a checkpoint is {META} and "
            f"{STATE}); the run cannot be resumed, only redone with --force"
        )


def _check_meta(meta: dict, path: Path) -> None:
    for key, kind in META_KEYS.items():
        value = meta.get(key)
        ok = isinstance(value, kind) or (kind is float and isinstance(value, int))
        if not ok or isinstance(value, bool):
            raise ConfigError(
                f"--resume: {path} is not a hexajax checkpoint (bad or missing {key!r})"
            )


def _check_state(state: dict, template: dict | None, path: Path) -> None:
    for key, value in state.items():
        if value.dtype.kind not in "biuf":
            raise ConfigError(f"--resume: {path}: entry {key!r} is not numeric")
        bad = np.isnan(value) if key.split(".")[-1] in INFINITE_OK else ~np.isfinite(value)
        if value.dtype.kind == "f" and np.any(bad):
            raise ConfigError(f"--resume: {path}: entry {key!r} holds non-finite values")
    if template is None:
        return
    if set(state) != set(template):
        missing, extra = sorted(set(template) - set(state)), sorted(set(state) - set(template))
        raise ConfigError(
            f"--resume: {path} does not match this run's optimiser state "
            f"(missing {missing}, unexpected {extra})"
        )
    for key, expected in template.items():
        expected = np.asarray(expected)
        if state[key].shape != expected.shape or state[key].dtype.kind != expected.dtype.kind:
            raise ConfigError(
                f"--resume: {path}: entry {key!r} has shape {state[key].shape} "
                f"({state[key].dtype}), expected {expected.shape} "
                f"({expected.dtype})"
            )


def load(directory: Path, template=None) -> tuple[Any, dict]:
    """(state, meta); numbers of the state come back as 0-d arrays of their saved dtype.
    ``template``: the state pytree a fresh run starts from, which the saved one must match and
    whose structure it is returned in, as JAX arrays (without one: {path name: NumPy array})."""
    directory = Path(directory)
    meta = load_json(directory / META, "--resume")
    _check_meta(meta, directory / META)
    if _meta_digest(meta) != meta["meta_sha256"]:
        raise ConfigError(
            f"--resume: {directory / META} was edited or damaged (its checksum does not match)"
        )
    npz = directory / STATE
    raw = read_bytes(npz, "--resume", max_bytes=2**30)
    if hashlib.sha256(raw).hexdigest() != meta["state_sha256"]:
        raise ConfigError(f"--resume: {npz} does not match {META} (truncated or edited)")
    try:
        with np.load(io.BytesIO(raw), allow_pickle=False) as data:
            state = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError):
        raise ConfigError(f"--resume: {npz} is truncated or not a hexajax checkpoint") from None
    if "__step__" not in state or state["__step__"].shape != ():
        raise ConfigError(f"--resume: {npz} is not a hexajax checkpoint (no step)")
    step = int(state.pop("__step__"))
    if step != meta["step"]:
        raise ConfigError(
            f"--resume: checkpoint in {directory}: state is of step {step}, "
            f"meta of step {meta['step']}"
        )
    if template is None:
        _check_state(state, None, npz)
        return state, meta
    expected = arrays(template)
    _check_state(state, expected, npz)
    # JAX arrays, as a running search holds them: NumPy's would make an eager step's mixed
    # arithmetic NumPy's (an np.float64 constant promotes a float32 state to float64), and a
    # resumed run would drift from an uninterrupted one in the last bits.
    leaves = [jnp.asarray(state[k]) for k in expected]
    return jax.tree.unflatten(jax.tree.structure(template), leaves), meta
