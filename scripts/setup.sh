#!/usr/bin/env bash
# Set-up on a fresh machine: a virtual environment in .venv with the package (editable) and everything the
# demo and the tests need. Idempotent. PyTorch is pinned to the CPU build (2.13.0), which this machine kind
# installs from local disk; an unpinned torch would pull a multi-GB CUDA build. Chromium, which the browser
# tests and scripts/screenshots.py drive, is installed by scripts/chromium.sh (run by scripts/test.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
step() { echo "[setup $(date +%H:%M:%S)] $*"; }
if [ ! -x .venv/bin/python ]; then
    step "creating the virtual environment .venv"
    "$PY" -m venv .venv
fi
. .venv/bin/activate
step "upgrading pip"
python -m pip install --quiet --upgrade pip >/dev/null 2>&1 || true
step "installing PyTorch 2.13.0 (CPU build)"
python -m pip install --quiet "torch==2.13.0"
step "installing autolycus-mj (editable) with the rl, test, sweep and shots extras"
python -m pip install --quiet -e ".[rl,test,sweep,shots]"
step "done"
