#!/usr/bin/env bash
# Run the test suite. Creates .venv (if missing) and installs coopac with its test extras first.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${COOPAC_VENV:-.venv}"
if [ ! -x "$VENV/bin/python" ]; then
  python3 -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install -q --upgrade pip
"$VENV/bin/python" -m pip install -q -e '.[test,ray]'
exec "$VENV/bin/python" -m pytest -q "$@"
