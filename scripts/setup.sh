#!/usr/bin/env bash
# Set-up on a fresh machine: a virtual environment in .venv with the package (editable) and everything the
# demo and the tests need. Idempotent. PyTorch is pinned to the CPU build (2.13.0), which this machine kind
# installs from local disk; an unpinned torch would pull a multi-GB CUDA build.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    "$PY" -m venv .venv
fi
. .venv/bin/activate
python -m pip install --quiet --upgrade pip >/dev/null 2>&1 || true
python -m pip install --quiet "torch==2.13.0"
python -m pip install --quiet -e ".[rl,test,sweep,shots]"
