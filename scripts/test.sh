#!/usr/bin/env bash
# Set-up + the full test suite (slow tests included). Extra arguments go to pytest. The concealed-effect matrix
# (marker "campaign": ~10 diagnoses of 4-5 min CPU each) is left out of the default run to keep CI well inside its
# time; `bash scripts/test.sh -m campaign` runs it (a later -m replaces the default one).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/chromium.sh
. .venv/bin/activate
ruff check autolycus_mj envs training tests bench
python -m pytest -q -rs --durations=15 -m "not campaign" "$@"
