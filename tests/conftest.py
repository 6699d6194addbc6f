"""Strict numerics for the whole suite: float64 (tight tolerances), no implicit rank promotion."""

import os

import jax
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")

# The CLI's persistent compilation cache stays off in the test process (jax's config is global);
# tests/test_compile_cache.py runs the CLI in subprocesses with a cache of its own.
os.environ.setdefault("HEXAJAX_NO_CACHE", "1")


def _mapped_regions() -> int:
    try:
        with open("/proc/self/maps") as f:
            return sum(1 for _ in f)
    except OSError:  # not Linux
        return 0


MAP_LIMIT_SHARE = 0.5  # of vm.max_map_count (65,530 by default)


@pytest.fixture(autouse=True, scope="module")
def _free_compiled_functions_near_the_map_limit():
    """Every compiled XLA CPU function holds memory mappings; the whole suite compiles enough
    of them to exhaust the kernel's per-process limit (vm.max_map_count), at which point LLVM
    aborts the process. Tests share compiles within a module, so after a module the caches
    are dropped once the process holds half the limit."""
    yield
    try:
        with open("/proc/sys/vm/max_map_count") as f:
            limit = int(f.read())
    except (OSError, ValueError):
        return
    if _mapped_regions() > MAP_LIMIT_SHARE * limit:
        jax.clear_caches()
