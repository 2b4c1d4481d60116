#!/usr/bin/env bash
# Lint the dashboard JavaScript (backend/carewatch/frontend/js) with ESLint (eslint.config.js).
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/node-tools.sh
npx --no-install eslint backend/carewatch/frontend/js
