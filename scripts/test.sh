#!/usr/bin/env bash
# Run the test suite. Creates .venv (if missing) and installs coopac with its test extras first.
set -euo pipefail
source "$(dirname "$0")/_venv.sh" test,ray
exec "$VENV/bin/python" -m pytest -q "$@"
