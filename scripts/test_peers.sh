#!/usr/bin/env bash
# Cross-simulator tests (tests/peers): hexajax against rotorpy and crazyflow, flown open loop on
# the same schedules. The peers pin their own jax (crazyflow refuses jax 0.10.2), so they get a
# venv of their own and never become dependencies of the package. CI (.ci/run) runs this after
# the main suite.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv-peers
.venv-peers/bin/python -m pip install -q --upgrade pip setuptools
.venv-peers/bin/python -m pip install -q -e . "rotorpy==3.0.0" "crazyflow==0.4.0" "jax==0.10.1" \
  "pytest>=8"
export JAX_PLATFORMS=cpu HEXAJAX_PEERS=required  # a missing peer fails instead of skipping
exec .venv-peers/bin/python -m pytest -q -p no:cacheprovider tests/peers "$@"
