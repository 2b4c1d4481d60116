#!/usr/bin/env bash
# Lint the dashboard JavaScript (backend/carewatch/frontend/js) with ESLint (eslint.config.js).
# Installs the pinned dev tools (package-lock.json) when node_modules is missing or older than the lock
# file; npm writes node_modules/.package-lock.json last, so that file dates the install.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -f node_modules/.package-lock.json ] || [ package-lock.json -nt node_modules/.package-lock.json ]; then
    npm ci --no-audit --no-fund --silent
fi
npx --no-install eslint backend/carewatch/frontend/js
