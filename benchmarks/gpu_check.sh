#!/usr/bin/env bash
# The accelerator check, prepared to run in under 10 minutes on a machine with no network that has JAX with
# CUDA, optax and numpy but not gymnasium, mujoco or tensorboardX.
#
#   bash benchmarks/gpu_wheels.sh        # here, beforehand: download those wheels for Python 3.12 (x86_64)
#   bash benchmarks/gpu_check.sh         # there (the device tool carries benchmarks/.wheels-py312)
#   bash benchmarks/gpu_check.sh --cpu   # anywhere, on the CPU, with the project's own environment
#
# On the accelerator it installs the missing packages from benchmarks/.wheels-py312 only (pip --no-index) and
# runs coopac from src/ (PYTHONPATH) without installing it; with --cpu it uses $PYTHON, else .venv
# (scripts/_venv.sh). Extra arguments go to benchmarks/gpu_check.py (--learn, --window, --sweep-steps).
set -euo pipefail
cd "$(dirname "$0")/.."
if [ "${1:-}" = "--cpu" ]; then
  if [ -z "${PYTHON:-}" ]; then source scripts/_venv.sh test >/dev/null; PYTHON="$VENV/bin/python"; fi
  exec "$PYTHON" benchmarks/gpu_check.py "$@"
fi
PY="${PYTHON:-python3}"
WHEELS=benchmarks/.wheels-py312
if ! "$PY" -c "import gymnasium, mujoco, tensorboardX, tqdm" 2>/dev/null; then
  [ -d "$WHEELS" ] || { echo "gpu_check: no $WHEELS; run benchmarks/gpu_wheels.sh first (it needs the registry)"; exit 2; }
  echo "gpu_check: installing gymnasium, mujoco, tensorboardX and tqdm from $WHEELS (no network)"
  "$PY" -m pip install -q --no-index --find-links "$WHEELS" gymnasium mujoco tensorboardX tqdm
fi
export PYTHONPATH="$PWD/src${PYTHONPATH:+:$PYTHONPATH}"
exec "$PY" benchmarks/gpu_check.py "$@"
