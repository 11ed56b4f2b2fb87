#!/usr/bin/env bash
# The main job on a sensible default, in a few minutes on a laptop: TD3 and "Our TD3 (II)" (2 competing,
# cooperating pairs) on Pendulum-v1, 15k steps each, then the report (table + learning curves).
set -euo pipefail
source "$(dirname "$0")/_venv.sh" report
OUT="${1:-runs/quickstart}"
for coop in none II; do
  "$VENV/bin/coopac" train --algo td3 --coop "$coop" --env Pendulum-v1 --seeds 0 --steps 15000 --warmup 1000 \
    --eval-every 1000 --out "$OUT" --overwrite
done
"$VENV/bin/coopac" report "$OUT" --out "$OUT/report"
echo "open $OUT/report/report.md and $OUT/report/curves_td3.png"
