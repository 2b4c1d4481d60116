#!/usr/bin/env bash
# Set up and run the whole test suite (SQLite and the local PostgreSQL server).
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
./scripts/ensure-postgres.sh || echo "warning: PostgreSQL is not available; postgres tests will fail" >&2
exec .venv/bin/python -m pytest -q "$@"
