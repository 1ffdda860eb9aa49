#!/usr/bin/env bash
# Do two builds of `dnmap` compute the same bytes? For a change that must not change results (a refactor,
# a move, a build flag): simulates a street, maps and meshes it, evaluates the mesh, once with each build,
# and compares every output byte for byte. Training and simulation are deterministic for a seed, so any
# difference is a change of behaviour.
# Usage: core/bench/same_results.sh DNMAP_A DNMAP_B [OUT]   (e.g. an old worktree's build/core/dnmap)
#   env: SEED=3 SCANS=10 ITERATIONS=1500
# Prints one line per output (identical / DIFFERENT) and the second build's metrics; exits 1 on a difference.
set -euo pipefail
a=$1 b=$2 out=${3:-/tmp/dnmap-same-results}
seed=${SEED:-3} scans=${SCANS:-10} iterations=${ITERATIONS:-1500}
rm -rf "$out"
for tag in a b; do
  bin=$a; [[ $tag == b ]] && bin=$b
  mkdir -p "$out/$tag"
  "$bin" sim --seed "$seed" --robots 1 --scans "$scans" --out "$out/$tag/sim" --quiet > "$out/$tag/sim.json"
  "$bin" map --data "$out/$tag/sim/robot_0" --out "$out/$tag/map" --set train.iterations="$iterations" --json \
    > "$out/$tag/map.json" 2> "$out/$tag/map.log"
  "$bin" eval "$out/$tag/map/mesh.ply" --gt "$out/$tag/sim/gt_observed.ply" --poses "$out/$tag/sim/robot_0" --json \
    > "$out/$tag/eval.json"
done
status=0
if diff -r -q "$out/a/sim" "$out/b/sim" > /dev/null; then echo "sim: identical"; else echo "sim: DIFFERENT"; status=1; fi
for f in map/map.dnm map/mesh.ply eval.json; do
  if cmp -s "$out/a/$f" "$out/b/$f"; then echo "$f: identical"; else echo "$f: DIFFERENT"; status=1; fi
done
cat "$out/b/eval.json"
exit $status
