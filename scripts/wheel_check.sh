#!/usr/bin/env bash
# The package as a pip user gets it: build the wheel, install it into a fresh virtual environment, run
# `coopac --help`, `coopac report --help` and a 300-step `coopac train` from there (outside the source tree).
#   bash scripts/wheel_check.sh [PYTHON]     (PYTHON: one that has `build`; default .venv/bin/python)
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${1:-.venv/bin/python}"
TMP="$(mktemp -d)"
trap 'rm -rf "$TMP"' EXIT
"$PY" -m build --wheel --outdir "$TMP/dist" . > "$TMP/build.log" 2>&1 || { tail -20 "$TMP/build.log"; exit 1; }
python3 -m venv "$TMP/venv"
"$TMP/venv/bin/python" -m pip install -q "$TMP"/dist/coopac-*.whl
cd "$TMP"
"$TMP/venv/bin/coopac" --help > /dev/null
"$TMP/venv/bin/coopac" report --help > /dev/null  # loaded by its module's name (cli.COMMANDS)
"$TMP/venv/bin/coopac" train --algo td3 --env Pendulum-v1 --steps 300 --preset quick --hidden 16,16 \
  --batch-size 16 --out "$TMP/runs" --no-progress --no-tensorboard
test -f "$TMP/runs/Pendulum-v1/td3/seed0/done.json"
echo "wheel check: $(basename "$TMP"/dist/coopac-*.whl) installs, coopac --help, coopac report --help and a 300-step train run"
