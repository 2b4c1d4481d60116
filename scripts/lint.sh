#!/usr/bin/env bash
# Every linter and type check that CI runs: ruff (lint + format), mypy on backend/carewatch, ESLint on the dashboard.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
.venv/bin/ruff check backend tests benchmarks
.venv/bin/ruff format --check backend tests benchmarks
.venv/bin/python -m mypy
./scripts/lint-js.sh
