#!/usr/bin/env bash
# Scale-out benchmark (docs/scaling.md): SHARDS dnmap-server shards, each in a network namespace of its own
# (a "host"), joined by a bridge in a further namespace, with ROBOTS robots (a 64-beam scan at RATE Hz
# each, SCANS scans) in another; LAN profiles, multicast discovery on 192.0.2.0/24. Every update is a full
# one (update.refine_iterations=0), as in server/bench/latency.sh. Measures the submaps absorbed and the
# tile updates published per second of wall clock, from the robots' start until every shard is idle, each
# shard's CPU time (the cores are shared: on one
# machine the shards compete for them), and the time from a submap's stamp to its first tile (and to the
# last tile of every region it feeds, whichever shard owns them). Prints one JSON object. Needs root.
# Usage: server/bench/shards.sh [BUILD_DIR] (env: SHARDS=2 ROBOTS=4 RATE=2 SCANS=20 OUT=/tmp/dnmap-shards)
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
bin=${1:-$root/build}
shards=${SHARDS:-2}; robots=${ROBOTS:-4}; rate=${RATE:-2}; scans=${SCANS:-20}
out=${OUT:-/tmp/dnmap-shards}
[[ $(id -u) -eq 0 ]] || { echo "shards.sh: needs root (ip netns)"; exit 2; }
source "$root/deploy/dds-domain.sh"
take_dds_domain
tag=$$
sw=dnmap_bsw_$tag
hosts=()
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  wait 2>/dev/null || true
  for h in "${hosts[@]}"; do ip netns del "$h" 2>/dev/null || true; done
  ip netns del "$sw" 2>/dev/null || true
}
trap cleanup EXIT
ip netns add "$sw"
ip -n "$sw" link add br0 type bridge
ip -n "$sw" link set br0 type bridge mcast_snooping 0
ip -n "$sw" link set br0 up
add_host() {  # name index
  local ns=dnmap_b$1_$tag
  ip netns add "$ns"
  hosts+=("$ns")
  ip link add "bh$2_$tag" netns "$ns" type veth peer name "bs$2_$tag" netns "$sw"
  ip -n "$sw" link set "bs$2_$tag" master br0
  ip -n "$sw" link set "bs$2_$tag" up
  ip -n "$ns" link set lo up
  ip -n "$ns" addr add "192.0.2.$((10 + $2))/24" dev "bh$2_$tag"
  ip -n "$ns" link set "bh$2_$tag" up multicast on
  ip -n "$ns" route replace 224.0.0.0/4 dev "bh$2_$tag"
}
rm -rf "$out"; mkdir -p "$out"
"$bin/core/dnmap" sim --out "$out/city" --robots "$robots" --scans "$scans" --seed 2 > /dev/null
unset FASTRTPS_DEFAULT_PROFILES_FILE CYCLONEDDS_URI
ids=$(seq -s, -f 'shard-%g' 0 $((shards - 1)))
[[ $shards == 1 ]] && ids=""
server_pids=()
for k in $(seq 0 $((shards - 1))); do
  add_host "s$k" "$k"
  vendor=fastdds; (( k % 2 == 1 )) && vendor=cyclonedds
  ip netns exec "dnmap_bs${k}_$tag" "$bin/server/dnmap-server" --store "$out/server-$k.db" --domain "$domain" \
    --vendor "$vendor" --dds-profile lan --config "$root/deploy/config/demo-server.yaml" \
    --set server.id="shard-$k" --set shards.ids="$ids" --set server.latency_log="$out/latency-$k.jsonl" \
    --set update.refine_iterations=0 "${@:2}" > "$out/server-$k.log" 2>&1 &
  server_pids+=($!); pids+=($!)
done
add_host robots "$shards"
sleep 2  # the shards load the model and discover each other
start=$(date +%s.%N)
robot_pids=()
for k in $(seq 0 $((robots - 1))); do
  ip netns exec "dnmap_brobots_$tag" "$bin/client/dnmap-client" robot --data "$out/city/robot_$k" --robot-id "robot_$k" \
    --domain "$domain" --dds-profile lan --rate "$rate" --timeout 120 > "$out/robot_$k.json" 2> "$out/robot_$k.log" &
  robot_pids+=($!); pids+=($!)
done
for p in "${robot_pids[@]}"; do wait "$p" || true; done
# Until every shard reports no dirty region (bounded).
for _ in $(seq 1 1200); do
  idle=1
  for k in $(seq 0 $((shards - 1))); do
    grep 'status:' "$out/server-$k.log" | tail -n 1 | grep -q ' 0 dirty regions' || idle=0
  done
  [[ $idle == 1 ]] && break
  sleep 0.5
done
end=$(date +%s.%N)
cpu=()
hz=$(getconf CLK_TCK)
for p in "${server_pids[@]}"; do
  read -r -a st < "/proc/$p/stat"
  cpu+=("$(( st[13] + st[14] ))")
done
for p in "${server_pids[@]}"; do kill "$p" 2>/dev/null || true; done
wait "${server_pids[@]}" 2>/dev/null || true
python3 - "$out" "$shards" "$robots" "$rate" "$scans" "$start" "$end" "$hz" "${cpu[@]}" <<'PY'
import json, sys, glob, re
out, shards, robots, rate, scans = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), int(sys.argv[5])
start, end, hz = float(sys.argv[6]), float(sys.argv[7]), float(sys.argv[8])
cpu = [int(c) / hz for c in sys.argv[9:]]
first, last, per = {}, {}, []
for k in range(shards):
    rows = [json.loads(l) for l in open(f"{out}/latency-{k}.jsonl")] if glob.glob(f"{out}/latency-{k}.jsonl") else []
    for r in rows:
        key = (r["robot"], r["seq"])
        first[key] = min(first.get(key, 1e18), r["latency_s"])
        last[key] = max(last.get(key, 0.0), r["latency_s"])
    log = open(f"{out}/server-{k}.log").read()
    tiles = len(re.findall(r"\] tile \(", log))
    regions = len(set(re.findall(r"\] tile \((-?\d+,-?\d+)\)", log)))
    stored = re.findall(r"status: (\d+) submaps stored", log)
    per.append({"shard": f"shard-{k}", "tile_updates": tiles, "regions": regions, "cpu_s": round(cpu[k], 1),
                "submaps_stored": int(stored[-1]) if stored else 0})
lat, lat_all = sorted(first.values()), sorted(last.values())
def pct(p, v):
    return round(v[min(len(v) - 1, int(p * len(v)))], 3) if v else None
rb = [json.load(open(p)) for p in sorted(glob.glob(f"{out}/robot_*.json"))]
wall = end - start
tiles = sum(s["tile_updates"] for s in per)
print(json.dumps({"bench": "shards", "shards": shards, "robots": robots, "rate_hz": rate, "scans_per_robot": scans,
  "submaps_published": sum(r["published"] for r in rb), "submaps_accepted": sum(r["accepted"] for r in rb),
  "resent": sum(r["resent"] for r in rb), "unanswered": sum(r["unanswered"] for r in rb),
  "wall_s": round(wall, 1), "submaps_per_s": round(sum(r["accepted"] for r in rb) / wall, 2),
  "tile_updates": tiles, "tile_updates_per_s": round(tiles / wall, 2),
  "cpu_s": round(sum(cpu), 1), "per_shard": per,
  "p50_s": pct(0.5, lat), "p95_s": pct(0.95, lat), "all_regions_p50_s": pct(0.5, lat_all),
  "all_regions_p95_s": pct(0.95, lat_all), "load_average": float(open("/proc/loadavg").read().split()[0])}))
PY
