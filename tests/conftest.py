"""Strict numerics for the whole suite: float64 (tight tolerances), no implicit rank promotion."""

import os

import jax

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")

# The CLI's persistent compilation cache stays off in the test process (jax's config is global);
# tests/test_compile_cache.py runs the CLI in subprocesses with a cache of its own.
os.environ.setdefault("HEXAJAX_NO_CACHE", "1")
