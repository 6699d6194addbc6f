#!/usr/bin/env bash
# Install hexajax with its test dependencies into .venv and run the test suite.
# The README's Quick start and CI (.ci/run) both call this script: one source of truth.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip setuptools
.venv/bin/python -m pip install -q -e ".[dev]"
export JAX_PLATFORMS=cpu
# The style is the formatter's and the linter's (pyproject.toml [tool.ruff]), the types the type
# checker's on hexajax/ and tuning/ ([tool.mypy]): CI fails on any of them.
.venv/bin/ruff format --check --quiet hexajax tuning tests experiments scripts examples notebooks
.venv/bin/ruff check --quiet hexajax tuning tests experiments scripts examples notebooks
.venv/bin/mypy
# Which CPU ran the suite (XLA's float64 code differs in its last bits between CPUs: tests compare
# such results to round-off, tests/roundoff.py), and its cores.
echo "test machine: $(grep -m1 'model name' /proc/cpuinfo 2>/dev/null | cut -d: -f2- | xargs), $(nproc) cores; flags: $(grep -m1 -o -w 'avx512f\|avx2' /proc/cpuinfo 2>/dev/null | sort -u | xargs)"
# One persistent compilation cache for the whole run, emptied first (every run starts cold, as
# on a fresh machine): the CLI runs in subprocesses, the notebooks' kernels, the multi-process
# tunes and the two workers load what another process of the run compiled. The CLI's own cache
# stays off (tests/conftest.py); tests/test_compile_cache.py points the CLI at caches of its own.
rm -rf .test-cache
export JAX_COMPILATION_CACHE_DIR="$PWD/.test-cache/jax"
export JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS=1
# One worker per core, each test file on one worker (tests share compiled functions within a
# file); HEXAJAX_TEST_WORKERS=0 runs in this process. The slowest tests are listed at the end
# (the suite is over its ~20 min goal on 2 cores: this is where to look).
exec .venv/bin/python -m pytest -q --durations=15 -n "${HEXAJAX_TEST_WORKERS:-auto}" --dist loadfile "$@"
