"""Strict numerics for the whole suite: float64 (tight tolerances), no implicit rank promotion;
and one persistent compilation cache for the whole run."""

import os
import shutil
import tempfile

# One compilation cache for the run, made here before jax is imported and before pytest-xdist
# starts its workers, who inherit it through the environment, as do the CLI subprocesses, the
# notebooks' kernels and the multi-process tests: a function compiled by one test file (or
# worker, or process) loads from disk in the next instead of compiling again (the suite is
# mostly compile time). A hit is the same executable, so results do not change. It starts
# empty and is removed at the end (pytest_sessionfinish); a cache the caller set is kept.
SUITE_CACHE_ENV = "HEXAJAX_SUITE_CACHE"
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="hexajax-suite-cache-")
    os.environ[SUITE_CACHE_ENV] = os.environ["JAX_COMPILATION_CACHE_DIR"]
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")

import jax  # noqa: E402
import pytest  # noqa: E402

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


def pytest_sessionfinish(session):
    if "PYTEST_XDIST_WORKER" not in os.environ and os.environ.get(SUITE_CACHE_ENV):
        shutil.rmtree(os.environ[SUITE_CACHE_ENV], ignore_errors=True)
