#!/usr/bin/env bash
# Install the pinned JavaScript dev tools (package-lock.json: ESLint, axe-core for the accessibility
# test) when node_modules is missing or older than the lock file; npm writes
# node_modules/.package-lock.json last, so that file dates the install.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -f node_modules/.package-lock.json ] || [ package-lock.json -nt node_modules/.package-lock.json ]; then
    npm ci --no-audit --no-fund --silent
fi
