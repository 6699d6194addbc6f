#!/usr/bin/env bash
# Install hexajax with its test dependencies into .venv and run the test suite.
# The README's Quick start and CI (.ci/run) both call this script: one source of truth.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[dev]"
export JAX_PLATFORMS=cpu
exec .venv/bin/python -m pytest -q "$@"
