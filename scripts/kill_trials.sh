#!/usr/bin/env bash
# Kill trials (#16): `mov3d train`, `mov3d synth bank` and `mov3d train-tracker` each killed with SIGKILL
# at TRIALS random moments; every rerun must resume, end bit-identical to an uninterrupted run, and no
# file may be left half-written. Prints JSON; exit 1 when a trial fails.
# Usage: bash scripts/kill_trials.sh [TRIALS] [WORKDIR]
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh > /dev/null
exec .venv/bin/python -m mov3d.testing.kill --trials "${1:-10}" ${2:+--work "$2"}
