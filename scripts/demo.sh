#!/usr/bin/env bash
# Set up and run the CareWatch demo; every option is passed on to `carewatch demo`
# (--port, --mail-port, --webhook-port, --data-dir, --seconds, ...).
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/carewatch ]; then
    # The install prints nothing for a minute or two: say what it is doing.
    "${PYTHON:-python3}" - <<'PY'
try:
    import tomllib

    with open("pyproject.toml", "rb") as f:
        project = tomllib.load(f)["project"]
    names = [d.split("==")[0].split("[")[0] for d in project["dependencies"]]
    tools = [d.split("==")[0] for d in project["optional-dependencies"]["test"]]
    what = f"its {len(names)} pinned packages ({', '.join(names[:6])}, ...) and the test tools ({', '.join(tools[:5])}, ...)"
except Exception:  # Python < 3.11: setup.sh says what is wrong
    what = "its pinned packages"
print(f"CareWatch demo, first run: installing CareWatch into .venv/ with {what}: about 1–2 minutes.", flush=True)
PY
fi
./scripts/setup.sh
exec .venv/bin/carewatch demo --data-dir "${CAREWATCH_DEMO_DIR:-demo-data}" "$@"
