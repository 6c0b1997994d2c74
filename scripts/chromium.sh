#!/usr/bin/env bash
# Debian's Chromium for the browser tests (tests/test_html_report.py) and scripts/screenshots.py: installed
# when missing and apt-get can (root); otherwise those tests skip and say why. The demo does not need it.
set -euo pipefail
step() { echo "[setup $(date +%H:%M:%S)] $*"; }
if ! command -v chromium >/dev/null 2>&1; then
    if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
        step "installing Chromium (apt-get install -y chromium) for the browser tests and screenshots"
        { DEBIAN_FRONTEND=noninteractive timeout 900 apt-get install -y chromium >/dev/null 2>&1 || { timeout 300 apt-get update >/dev/null 2>&1 \
            && DEBIAN_FRONTEND=noninteractive timeout 900 apt-get install -y chromium >/dev/null 2>&1; }; } \
            || step "Chromium not installed: the browser tests will be skipped"
    else
        step "Chromium not found (apt-get install -y chromium as root): the browser tests will be skipped"
    fi
fi
