"""JAX's persistent compilation cache for the CLI: a second ``hexajax tune`` or ``sweep`` loads
its compiled rollouts from disk instead of compiling them again.

The cache lives in ``$HEXAJAX_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/hexajax/jax`` (default
``~/.cache/hexajax/jax``), one subdirectory per jax version. ``--no-cache`` or
``HEXAJAX_NO_CACHE=1`` switches it off. Only the CLI turns it on (a library import never
writes to the user's cache directory). A damaged entry (truncated or overwritten file) makes
jax warn and compile afresh; hexajax prints one line and removes the entries that do not
decompress at once, so the fresh compile is stored in their place. Nothing prunes old
jax-version directories: delete the cache directory at any time (one compile per function).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import warnings
from pathlib import Path

DISABLE_ENV = "HEXAJAX_NO_CACHE"
DIR_ENV = "HEXAJAX_CACHE_DIR"
MIN_COMPILE_S = 0.5  # smaller compiles are not worth a file (jax's default: 1 s)
DAMAGED = "Error reading persistent compilation cache entry"


def disabled_by_env() -> bool:
    return os.environ.get(DISABLE_ENV, "").strip().lower() not in ("", "0", "false", "no")


def directory() -> Path | None:
    import jax

    if os.environ.get(DIR_ENV):
        try:
            return Path(os.environ[DIR_ENV]).expanduser() / f"jax-{jax.__version__}"
        except RuntimeError:  # ~user of a user this machine does not have
            return None
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "hexajax" / "jax" / f"jax-{jax.__version__}"


def enable() -> Path | None:
    """Turn the cache on (unless disabled by the environment); returns its directory, or None
    if it is off or cannot be written (a run without a cache is still a correct run). jax
    creates the directory at the first compile, so a refused command leaves none behind."""
    if disabled_by_env():
        return None
    import jax

    path = directory()
    if path is None:
        warnings.warn(
            f"compilation cache {os.environ[DIR_ENV]}: no such user's home directory; "
            "compiling without it",
            stacklevel=2,
        )
        return None
    existing = next(p for p in (path, *path.parents) if p.exists())
    if not (existing.is_dir() and _writable(existing)):
        warnings.warn(f"compilation cache {path}: not writable; compiling without it", stacklevel=2)
        return None
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_S)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path


def _writable(directory: Path) -> bool:
    """Whether a directory can be created in ``directory`` — tried, not inferred from its
    permission bits (root passes ``os.access`` on /proc, where nothing can be created)."""
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".hexajax-probe-", dir=directory))
    except OSError:
        return False
    return True


def is_damage_warning(message) -> bool:
    return str(message).startswith(DAMAGED)


def remove_unreadable(path: Path) -> int:
    """Delete the cache entries that do not decompress (what jax could not read); returns how
    many. Called when jax reports a damaged entry, before it stores the fresh compile."""
    try:  # jax's own reader of an entry (not public API: if it moves, leave the cache alone)
        from jax._src import compilation_cache as cc
    except ImportError:
        return 0
    removed = 0
    for entry in Path(path).glob("*-cache"):
        try:
            cc.extract_executable_and_time(cc.decompress_executable(entry.read_bytes()))
        except Exception:  # any failure to read it back: drop it, jax recompiles once
            try:
                entry.unlink() if entry.is_file() else shutil.rmtree(entry)
                removed += 1
            except OSError:
                pass
    return removed
