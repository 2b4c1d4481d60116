#!/usr/bin/env bash
# Create .venv (if missing) and install CareWatch with its pinned test dependencies.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
    "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --disable-pip-version-check -e '.[test]'
if command -v npm >/dev/null 2>&1; then
    ./scripts/node-tools.sh  # ESLint and axe-core, for the linters and the dashboard's accessibility test
else
    echo "warning: npm is missing: the JavaScript lint and the dashboard's accessibility test need it" >&2
fi
