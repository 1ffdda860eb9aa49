#!/usr/bin/env bash
# Server benchmark: K robots each sending a 64-beam scan at R Hz; measures the time from a submap's
# publication (its stamp) to the first tile update that includes it (server.latency_log; all_regions_*:
# to the last of the tiles of every region it feeds), and whether
# ingest keeps up (every submap answered while the robots run, re-sends). Prints one JSON object.
# Usage: server/bench/latency.sh [BUILD_DIR] (env: ROBOTS=4 RATE=2 SCANS=20 OUT=/tmp/dnmap-latency)
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
bin=${1:-$root/build}
robots=${ROBOTS:-4}; rate=${RATE:-2}; scans=${SCANS:-20}
out=${OUT:-/tmp/dnmap-latency}
domain=${DOMAIN:-}
if [[ -z $domain ]]; then  # one no other run or test holds, until this script ends (deploy/dds-domain.sh)
  source "$root/deploy/dds-domain.sh"
  take_dds_domain
fi
rm -rf "$out"; mkdir -p "$out"
"$bin/core/dnmap" sim --out "$out/city" --robots "$robots" --scans "$scans" --seed 2 > /dev/null
"$bin/server/dnmap-server" --store "$out/server.db" --domain "$domain" --config "$root/deploy/config/demo-server.yaml" \
  --set server.latency_log="$out/latency.jsonl" --set update.refine_iterations=0 "${@:2}" > "$out/server.log" 2>&1 &
server=$!
trap 'kill $server 2>/dev/null || true' EXIT
pids=()
for k in $(seq 0 $((robots - 1))); do
  "$bin/client/dnmap-client" robot --data "$out/city/robot_$k" --robot-id "robot_$k" --domain "$domain" --rate "$rate" \
    > "$out/robot_$k.json" 2> "$out/robot_$k.log" &
  pids+=($!)
done
for p in "${pids[@]}"; do wait "$p" || true; done
# Let the server catch up (bounded), then read the latencies.
for _ in $(seq 1 600); do
  grep 'status:' "$out/server.log" | tail -n 1 | grep -q ' 0 dirty regions' && break
  sleep 1
done
kill "$server" 2>/dev/null || true
python3 - "$out" "$robots" "$rate" "$scans" <<'PY'
import json, sys, glob, statistics
out, robots, rate, scans = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
rows = [json.loads(l) for l in open(f"{out}/latency.jsonl")] if glob.glob(f"{out}/latency.jsonl") else []
first, last = {}, {}
for r in rows:
    k = (r["robot"], r["seq"])
    first[k] = min(first.get(k, 1e18), r["latency_s"])
    last[k] = max(last.get(k, 0.0), r["latency_s"])
lat = sorted(first.values())
lat_all = sorted(last.values())  # until every region the submap feeds has published it
def pct(p, v=None):
    v = lat if v is None else v
    return v[min(len(v) - 1, int(p * len(v)))] if v else None
rb = [json.load(open(p)) for p in sorted(glob.glob(f"{out}/robot_*.json"))]
print(json.dumps({"bench": "server_latency", "robots": robots, "rate_hz": rate, "scans_per_robot": scans,
  "submaps_published": sum(r["published"] for r in rb), "submaps_accepted": sum(r["accepted"] for r in rb),
  "resent": sum(r["resent"] for r in rb), "unanswered": sum(r["unanswered"] for r in rb),
  "robot_seconds": max(r["seconds"] for r in rb) if rb else None,
  "submaps_in_tiles": len(lat), "p50_s": pct(0.5), "p95_s": pct(0.95), "max_s": lat[-1] if lat else None,
  "all_regions_p50_s": pct(0.5, lat_all), "all_regions_p95_s": pct(0.95, lat_all),
  "load_average": float(open("/proc/loadavg").read().split()[0])}))
PY
