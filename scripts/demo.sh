#!/usr/bin/env bash
# Set up and run the main job on its built-in default: `mov3d demo` (see README).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MPLBACKEND=Agg
exec .venv/bin/mov3d demo --progress "$@"
