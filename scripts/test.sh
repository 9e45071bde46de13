#!/usr/bin/env bash
# Set up (with the test tools) and run the checks: ruff, then the default pytest suite on all cores.
# Extra arguments go to pytest (e.g. `-m slow`, `-k voxel`).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh --dev
export MPLBACKEND=Agg
.venv/bin/ruff check src tests benchmarks
.venv/bin/python -m pytest -q -n auto "$@"
