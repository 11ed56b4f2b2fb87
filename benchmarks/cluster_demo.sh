#!/bin/bash
# A campaign on a Ray node that shares no disk with the driver, then status, collect and report from storage.
# The node runs in a mount namespace of its own with a private tmpfs over its scratch directory, so the
# driver's disk never holds a run directory. Needs root (unshare -m) and coopac[ray]. Usage:
#   bash benchmarks/cluster_demo.sh [WORKDIR]     (default /tmp/coopac-cluster-demo; removed first)
set -u
V=$(cd "$(dirname "$0")/.." && pwd)/.venv/bin
W=${1:-/tmp/coopac-cluster-demo}
rm -rf "$W" && mkdir -p "$W/driver" "$W/scratch" "$W/store"
export RAY_USAGE_STATS_ENABLED=0 COOPAC_SCRATCH="$W/scratch"
PORT=6397
unshare -m sh -c "mount -t tmpfs tmpfs $W/scratch && exec $V/ray start --head --port $PORT --num-cpus 2 \
  --node-ip-address 127.0.0.1 --include-dashboard false --disable-usage-stats --temp-dir $W/ray --block" \
  > "$W/node.log" 2>&1 &
NODE=$!
sleep 15
cd "$W/driver"
SEL="paper --cells sw:HalfCheetah --coops none,II --seeds 0 --smoke"
echo "== run";     "$V/coopac" reproduce run $SEL --backend ray --ray-address 127.0.0.1:$PORT --storage "$W/store" --results results
echo "== status";  "$V/coopac" reproduce status $SEL --storage "$W/store" --results results
echo "== collect"; "$V/coopac" reproduce collect $SEL --storage "$W/store" --results results
echo "== report";  "$V/coopac" report --storage "$W/store" --out report --reps 50 | tail -1
echo "== checkpoints or replay files on the driver's side (scratch included): $(find "$W/driver" "$W/scratch" \
  \( -name '*.npz' -o -name transitions.npy \) | wc -l)"
echo "== done on storage:"; find "$W/store" -name done.json
kill $NODE 2>/dev/null; sleep 2; pkill -9 -f "$W/ray/session"  # this demo's Ray only (its session directory)
