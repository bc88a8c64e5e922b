#!/usr/bin/env bash
# Debian's Chromium for the browser tests (Playwright's own browser download does not work offline).
# Fails when Chromium is missing and cannot be installed: the browser tests must run, not be skipped.
set -euo pipefail
if [ -x /usr/bin/chromium ]; then exit 0; fi
if [ "$(id -u)" != "0" ]; then
    echo "Chromium is missing: run 'sudo apt-get install -y chromium' (the browser tests need it)." >&2
    exit 1
fi
echo "Installing Debian chromium for the browser tests..."
apt-get update -qq
DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
if ! /usr/bin/chromium --version >/dev/null 2>&1; then
    echo "Chromium was installed but does not start: /usr/bin/chromium --version failed." >&2
    exit 1
fi
