#!/usr/bin/env bash
# Set up and run the whole test suite (SQLite and the local PostgreSQL server): what CI runs.
#   ./scripts/test.sh            everything, in order (reliability suite included)
#   ./scripts/test.sh --fast     the quick loop: neither slow nor reliability tests, on every core (pytest-xdist)
# Further arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
./scripts/ensure-postgres.sh || echo "warning: PostgreSQL is not available; postgres tests will fail" >&2
if [ "${1:-}" = "--fast" ]; then
    shift
    exec .venv/bin/python -m pytest -q -m "not slow and not reliability" -n auto "$@"
fi
exec .venv/bin/python -m pytest -q "$@"
