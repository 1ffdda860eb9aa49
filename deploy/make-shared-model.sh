#!/usr/bin/env bash
# Makes the pre-trained shared model (decoder + component sets) that dnmap-server serves with by default
# (bootstrap.mode pretrained): joint training on a generated city (another seed than the demo's and the
# benchmarks'), then, when the KITTI slice is there, further joint training on it starting from that
# model, so the model has seen both simulated and real scans.
# Usage: deploy/make-shared-model.sh [BUILD_DIR] (env: OUT=deploy/models/shared-model.dnsm,
#        KITTI=/work/shared/data/kitti-odometry-00, SCANS=40, ITERATIONS=3000)
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bin=${1:-$root/build}
out=${OUT:-$root/deploy/models/shared-model.dnsm}
kitti=${KITTI:-/work/shared/data/kitti-odometry-00}
scans=${SCANS:-40}
iterations=${ITERATIONS:-3000}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
mkdir -p "$(dirname "$out")"

"$bin/core/dnmap" sim --out "$work/city" --robots 1 --scans "$scans" --seed 7 --observed-range 50 > /dev/null
"$bin/core/dnmap" map --data "$work/city/robot_0" --out "$work/city_map" --quiet \
  --set train.iterations="$iterations" --shared-out "$work/city.dnsm"
model="$work/city.dnsm"
if [[ -d "$kitti/velodyne" ]]; then
  "$bin/core/dnmap" map --data "$kitti" --out "$work/kitti_map" --quiet --shared-in "$model" \
    --set train.iterations="$iterations" --shared-out "$work/both.dnsm"
  model="$work/both.dnsm"
fi
cp "$model" "$out"
"$bin/core/dnmap" info "$out" 2>/dev/null || true
echo "wrote $out ($(stat -c %s "$out") bytes)"
