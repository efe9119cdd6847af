#!/usr/bin/env bash
# Installs headless Chromium for the browser test of ioc.viz (tests/viz/test_meshcat.py), which
# screenshots an exported replay. Idempotent: does nothing when /usr/bin/chromium exists. Needs
# root (apt-get) on Debian/Ubuntu; without Chromium that test is skipped, not failed.
set -euo pipefail
if [ -x /usr/bin/chromium ]; then
    echo "chromium already installed: $(/usr/bin/chromium --version 2>/dev/null || true)"
    exit 0
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update
apt-get install -y chromium chromium-driver
/usr/bin/chromium --version
