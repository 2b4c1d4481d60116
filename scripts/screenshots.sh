#!/usr/bin/env bash
# Regenerate the dashboard screenshots that docs/dashboard.md embeds (docs/img/*.png): the browser tests
# that take them run against a seeded server in real Chromium and write them with CAREWATCH_DOCS_SCREENSHOTS=1.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
CAREWATCH_DOCS_SCREENSHOTS=1 .venv/bin/python -m pytest -q \
    tests/dashboard/test_annunciation.py -k screenshots
CAREWATCH_DOCS_SCREENSHOTS=1 .venv/bin/python -m pytest -q \
    tests/dashboard/test_views.py -k "speed_ranges or relatives_page or report_link or phone_layout or dark_mode"
ls -l docs/img/annunciation-*.png docs/img/views-*.png
