#!/usr/bin/env bash
# Set-up + the full test suite (slow tests included). Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/chromium.sh
. .venv/bin/activate
ruff check autolycus_mj envs training tests bench
python -m pytest -q -rs --durations=15 "$@"
