#!/usr/bin/env bash
# Set up and run the CareWatch demo.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
exec .venv/bin/carewatch demo --data-dir "${CAREWATCH_DEMO_DIR:-demo-data}" "$@"
