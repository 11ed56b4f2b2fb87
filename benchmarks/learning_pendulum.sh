#!/usr/bin/env bash
# The learning check: each method alone and with --coop II on Pendulum-v1, one seed, then the report.
#
#   bash benchmarks/learning_pendulum.sh                       # all ten methods, 20,000 steps, into runs/learning
#   STEPS=6000 ALGOS=sd3,gd3,pc SEEDS=0-4 OUT=runs/learning6k bash benchmarks/learning_pendulum.sh
#
# Threshold: a final return (mean of the evaluations in the last 10% of the budget) of at least -300.
# SD3, GD3 and PC evaluate K = 50 target samples per transition: on a 2-core CPU they run at 2-12 steps/s
# (about 1 hour per 10,000 steps with --coop II), the others at 40-230.
# Already finished runs are skipped and cut-off ones resumed, so the script can be run again after a stop.
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-.venv/bin/python}"
STEPS="${STEPS:-20000}"
ALGOS="${ALGOS:-td3,cal,darc,sd3,gd3,sw,mc,nstep,osq,pc}"
OUT="${OUT:-runs/learning}"
"$PY" -m coopac sweep --envs Pendulum-v1 --algos "$ALGOS" --coop none,II --seeds "${SEEDS:-0}" --steps "$STEPS" \
  --warmup 1000 --eval-every 1000 --eval-episodes 5 --threads 1 --out "$OUT" --no-progress
"$PY" -m coopac report "$OUT" --out "$OUT/report"
