#!/usr/bin/env bash
# Set up mov3d from nothing: a virtual environment in .venv with PyTorch (CPU build, pinned) and the
# package installed editable. `--dev` adds the test tools. Re-running is cheap: it reinstalls only
# when pyproject.toml or this script changed.
set -euo pipefail
cd "$(dirname "$0")/.."

TORCH_VERSION=2.13.0  # the CPU build on this machine's disk; a newer range pulls a multi-GB CUDA build
PYTHON=${PYTHON:-python3}
extras=""
[[ "${1:-}" == "--dev" ]] && extras="[dev]"

if ! "$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
  echo "mov3d needs Python 3.11 or newer (found: $("$PYTHON" --version 2>&1))" >&2
  exit 1
fi

stamp=".venv/.mov3d-setup${extras:+-dev}"
want="$(cat pyproject.toml scripts/setup.sh | sha256sum | cut -c1-16)"
if [[ -x .venv/bin/python && -f "$stamp" && "$(cat "$stamp")" == "$want" ]]; then
  exit 0
fi

[[ -x .venv/bin/python ]] || "$PYTHON" -m venv .venv
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet "torch==${TORCH_VERSION}"
.venv/bin/python -m pip install --quiet -e ".${extras}"
# CHOLMOD (scikit-sparse, built against Debian's SuiteSparse) makes modal analysis ~3x faster than
# SciPy's SuperLU; without it everything still works. scikit-sparse 0.5 does not build against
# Debian 12's SuiteSparse, 0.4.16 does.
if [[ "${MOV3D_NO_CHOLMOD:-0}" != 1 ]] && ! .venv/bin/python -c "import sksparse.cholmod" 2>/dev/null; then
  if command -v apt-get >/dev/null && [[ "$(id -u)" == 0 ]] && ! dpkg -s libsuitesparse-dev >/dev/null 2>&1; then
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libsuitesparse-dev \
      libopenblas0-pthread >/dev/null) || echo "could not apt-get install SuiteSparse" >&2
  fi
  .venv/bin/python -m pip install --quiet "scikit-sparse==0.4.16" \
    || echo "CHOLMOD not installed: modal analysis uses SciPy's SuperLU (slower, same results)" >&2
fi
# The report test opens report.html in headless Chromium (Debian's package); without it that one
# test is skipped.
if [[ -n "$extras" ]] && ! command -v chromium >/dev/null && command -v apt-get >/dev/null && [[ "$(id -u)" == 0 ]]; then
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) \
    || echo "could not apt-get install chromium: the report's browser test will be skipped" >&2
fi
echo "$want" > "$stamp"
echo "mov3d installed in .venv ($(.venv/bin/mov3d --version))"
