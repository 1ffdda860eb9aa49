#!/usr/bin/env bash
# Soak benchmark (issue 16): K robots each sending a 64-beam scan at R Hz for DURATION seconds against one
# server (each robot repeats its simulated route, numbering every pass after the last). Samples the
# server's RSS and the store's size while it runs, and prints one JSON object: submaps sent, acknowledged,
# refused by the store quota, unanswered and lost (acknowledged but not in the store: must be 0), the RSS
# samples with their slope after warm-up (the first WARMUP seconds, default a third of the run), the store
# size over time, and the submap-to-tile latency p50 / p95 (server.latency_log, as server/bench/latency.sh).
# Usage: server/bench/soak.sh [BUILD_DIR] [--set key=value ...]
#   env: ROBOTS=8 RATE=10 DURATION=600 SCANS=100 (per pass) BEAMS=64 COLUMNS=1024 QUOTA_GB=8 SAMPLE_S=5
#        ANSWER_TIMEOUT=60 (s robots wait for their last answers) CATCH_UP=DURATION/5 (s the server may
#        take to train what is left before it is stopped)
#        OUT=/tmp/dnmap-soak MAX_LOST=0 (exit 1 when more were lost, or when any submap went unanswered)
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
bin=${1:-$root/build}
robots=${ROBOTS:-8}; rate=${RATE:-10}; duration=${DURATION:-600}; scans=${SCANS:-100}
beams=${BEAMS:-64}; columns=${COLUMNS:-1024}; quota=${QUOTA_GB:-8}; sample_s=${SAMPLE_S:-5}
warmup=${WARMUP:-$((duration / 3))}
out=${OUT:-/tmp/dnmap-soak}
domain=${DOMAIN:-}
if [[ -z $domain ]]; then  # one no other run or test holds, until this script ends (deploy/dds-domain.sh)
  source "$root/deploy/dds-domain.sh"
  take_dds_domain
fi
export FASTRTPS_DEFAULT_PROFILES_FILE=${FASTRTPS_DEFAULT_PROFILES_FILE:-$root/deploy/dds/fastdds-loopback.xml}
export CYCLONEDDS_URI=${CYCLONEDDS_URI:-file://$root/deploy/dds/cyclonedds-loopback.xml}
rm -rf "$out"; mkdir -p "$out"
"$bin/core/dnmap" sim --out "$out/city" --robots "$robots" --scans "$scans" --beams "$beams" --columns "$columns" \
  --seed 2 > /dev/null
"$bin/server/dnmap-server" --store "$out/server.db" --domain "$domain" --config "$root/deploy/config/demo-server.yaml" \
  --set server.latency_log="$out/latency.jsonl" --set update.refine_iterations=0 --set store.quota_gb="$quota" \
  "${@:2}" > "$out/server.log" 2>&1 &
server=$!
pids=()
sampler=
cleanup() {
  for p in "${pids[@]}" $sampler; do kill "$p" 2>/dev/null || true; done
  kill "$server" 2>/dev/null || true
}
trap cleanup EXIT
# The sampler: seconds since start, server RSS (kB), store bytes on disk (database + WAL), one line each.
start=$(date +%s.%N)
(
  while kill -0 "$server" 2>/dev/null; do
    rss=$(awk '/^VmRSS:/ {print $2}' "/proc/$server/status" 2>/dev/null || echo 0)
    db=$(stat -c %s "$out/server.db" 2>/dev/null || echo 0)
    wal=$(stat -c %s "$out/server.db-wal" 2>/dev/null || echo 0)
    bytes=$((db + wal))
    echo "$(date +%s.%N) $start ${rss:-0} $bytes" | awk '{printf "%.1f %s %s\n", $1 - $2, $3, $4}'
    sleep "$sample_s"
  done
) > "$out/samples.txt" &
sampler=$!
for k in $(seq 0 $((robots - 1))); do
  "$bin/client/dnmap-client" robot --data "$out/city/robot_$k" --robot-id "robot_$k" --domain "$domain" \
    --rate "$rate" --duration "$duration" --timeout "${ANSWER_TIMEOUT:-60}" > "$out/robot_$k.json" 2> "$out/robot_$k.log" &
  pids+=($!)
done
for p in "${pids[@]}"; do wait "$p" || true; done
pids=()
robots_done=$(echo "$(date +%s.%N) $start" | awk '{print $1 - $2}')
# Let the server catch up (bounded: CATCH_UP seconds, by default a fifth of the run), then stop it.
for _ in $(seq 1 "${CATCH_UP:-$((duration / 5))}"); do
  grep 'status:' "$out/server.log" | tail -n 1 | grep -q ' 0 dirty regions' && break
  sleep 1
done
kill "$sampler" 2>/dev/null || true
sampler=
kill "$server" 2>/dev/null || true
for _ in $(seq 1 100); do kill -0 "$server" 2>/dev/null || break; sleep 0.2; done
kill -9 "$server" 2>/dev/null || true  # a stop that takes longer: the store is durable, nothing is lost
wait "$server" 2>/dev/null || true
/usr/bin/python3 - "$out" "$robots" "$rate" "$duration" "$warmup" "$robots_done" "$quota" <<'PY'
import glob, json, sqlite3, sys
out, robots, rate, duration, warmup, robots_done, quota = sys.argv[1:8]
robots, rate, duration, warmup, robots_done = int(robots), float(rate), float(duration), float(warmup), float(robots_done)
rb = [json.load(open(p)) for p in sorted(glob.glob(f"{out}/robot_*.json")) if open(p).read().strip()]
# Lost: acknowledged (accepted or duplicate of a stored one) but not in the store. Pruned submaps keep
# their row (docs/operations.md), so every acknowledged submap has one.
db = sqlite3.connect(f"file:{out}/server.db?mode=ro", uri=True)
stored = dict(db.execute("SELECT robot_id, COUNT(*) FROM submaps GROUP BY robot_id").fetchall())
pruned = db.execute("SELECT COUNT(*) FROM submaps WHERE pruned = 1").fetchone()[0]
lost = sum(max(0, r["accepted"] - stored.get(r["robot"], 0)) for r in rb)
samples = []
for line in open(f"{out}/samples.txt"):
    t, rss, size = line.split()
    samples.append((float(t), int(rss) / 1024.0, int(size) / 1e6))
def slope(points):  # least squares, per minute
    if len(points) < 2: return None
    n = len(points); mx = sum(p[0] for p in points) / n; my = sum(p[1] for p in points) / n
    sxx = sum((p[0] - mx) ** 2 for p in points)
    return 60.0 * sum((p[0] - mx) * (p[1] - my) for p in points) / sxx if sxx else None
after = [(t, r) for t, r, _ in samples if t >= warmup]
rows = [json.loads(l) for l in open(f"{out}/latency.jsonl")] if glob.glob(f"{out}/latency.jsonl") else []
first = {}
for r in rows:
    k = (r["robot"], r["seq"]); first[k] = min(first.get(k, 1e18), r["latency_s"])
lat = sorted(first.values())
pct = lambda p: round(lat[min(len(lat) - 1, int(p * len(lat)))], 3) if lat else None
log = open(f"{out}/server.log", errors="replace").read()
# The last status line's trainer counts ("4 trainers in memory (7 evicted, 0 rebuilt)").
import re
trainers = re.findall(r"(\d+) trainers in memory \((\d+) evicted, (\d+) rebuilt\)", log)
trainers = [int(x) for x in trainers[-1]] if trainers else [None, None, None]
print(json.dumps({"bench": "server_soak", "robots": robots, "rate_hz": rate, "duration_s": duration,
  "robot_seconds": max((r["seconds"] for r in rb), default=None), "robots_reporting": len(rb),
  "submaps_sent": sum(r["published"] for r in rb), "acknowledged": sum(r["accepted"] + r["duplicate"] for r in rb),
  "accepted": sum(r["accepted"] for r in rb), "refused_store_quota": sum(r.get("rejected_store_quota", 0) for r in rb),
  "rejected_other": sum(r["rejected"] - r.get("rejected_store_quota", 0) for r in rb),
  "unanswered": sum(r["unanswered"] for r in rb), "resent": sum(r["resent"] for r in rb), "lost": lost,
  "stored_rows": sum(stored.values()), "pruned": pruned, "store_quota_gb": float(quota),
  "rss_mb": [[round(t), round(r)] for t, r, _ in samples], "rss_warmup_s": warmup,
  "rss_slope_mb_per_min_after_warmup": round(slope(after), 2) if slope(after) is not None else None,
  "rss_max_mb": round(max((r for _, r, _ in samples), default=0)),
  "store_mb": [[round(t), round(s)] for t, _, s in samples],
  "store_max_mb": round(max((s for _, _, s in samples), default=0)),
  "submaps_in_tiles": len(lat), "latency_p50_s": pct(0.5), "latency_p95_s": pct(0.95),
  "trainers_in_memory": trainers[0], "evictions": trainers[1], "rebuilds": trainers[2],
  "replays_saved_on_eviction": log.count("saved (evicted)"), "replays_saved": log.count("] replay ("),
  "robots_done_s": round(robots_done, 1),
  "load_average": open("/proc/loadavg").read().split()[:3]}))
max_lost = int(__import__("os").environ.get("MAX_LOST", "0"))
sys.exit(1 if lost > max_lost or sum(r["unanswered"] for r in rb) > 0 or len(rb) < robots else 0)
PY
