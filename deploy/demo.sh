#!/usr/bin/env bash
# The whole product on one machine, on embedded defaults, over loopback DDS only:
# a simulated city with exact ground truth, dnmap-server, dnmap-viewer (a web page showing the map grow,
# its URL printed), three robots on different routes (one of them on Cyclone DDS, the others on Fast DDS:
# the vendors interoperate), and a client that follows the tiles, meshes the merged map and times local
# SDF queries. Exits 0 only if the map is complete and correct
# to the thresholds printed at the end.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
# DEMO_SKIP_SETUP=1 runs on an existing build (BUILD_DIR): the short variant that ctest runs
# (tests/CMakeLists.txt, label integration) sets it with fewer scans and deploy/config/demo-short-server.yaml.
if [[ ${DEMO_SKIP_SETUP:-0} != 1 ]]; then
  "$root/deploy/install-deps.sh"
  "$root/deploy/build.sh"
fi
bin=${BUILD_DIR:-$root/build}
out=${DEMO_OUT:-$root/out/demo}
scans=${DEMO_SCANS:-20}                   # scans per robot (1 m apart)
server_config=${DEMO_SERVER_CONFIG:-$root/deploy/config/demo-server.yaml}
query_points=${DEMO_QUERY_POINTS:-4000000}
eval_samples=${DEMO_EVAL_SAMPLES:-10000000}  # points sampled on each mesh for the metrics (SHINE's 10M)
# A DDS domain of this run's own, taken by lock until the demo and the processes it starts end
# (deploy/dds-domain.sh). DEMO_DOMAIN names one instead.
domain=${DEMO_DOMAIN:-}
if [[ -z $domain ]]; then
  source "$root/deploy/dds-domain.sh"
  take_dds_domain
fi
# Thresholds from measured runs (docs/benchmarks.md, "End-to-end demo", run 12 on 2026-12-16, trilinear
# weights and every mesh piece kept: F-score 89.5 %, Chamfer-L1 4.4 cm, precision 91.2 %, recall 88.0 %
# against the surface within 15 cm of a return)
# with room for the run-to-run spread that the timing of updates brings (which submaps each region's first
# updates see); the client meshes once the server reports no work left, refinement included.
min_fscore=${DEMO_MIN_FSCORE:-0.85}
max_chamfer=${DEMO_MAX_CHAMFER_M:-0.08}
min_precision=${DEMO_MIN_PRECISION:-0.87}
# Bytes of tiles the client receives over the whole demo against the final map's (issue 13's bound;
# measured 1.34-1.38x from the start, docs/benchmarks.md, runs 26-27).
max_stream=${DEMO_MAX_STREAM:-1.5}
export FASTRTPS_DEFAULT_PROFILES_FILE="$root/deploy/dds/fastdds-loopback.xml"
export CYCLONEDDS_URI="file://$root/deploy/dds/cyclonedds-loopback.xml"
# The server, the viewer, the robots and the client share this machine's cores: OpenMP threads that spin
# at their barriers would take the cores from the others (the test suite measured a third slower).
export OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-PASSIVE}
dnmap="$bin/core/dnmap"
server="$bin/server/dnmap-server"
client="$bin/client/dnmap-client"
viewer="$bin/client/dnmap-viewer"
viewer_port=${DEMO_VIEWER_PORT:-8090}  # loopback only; DEMO_VIEWER=0 runs without the viewer
# DEMO_SECURE=1: DDS-Security on every participant, with a PKI made into the out dir by
# deploy/security/dnmap-pki.sh (docs/security.md). Secured, a Fast DDS and a Cyclone DDS participant pair
# up only when the Cyclone one leads the handshake (robot_2 would not with a Fast server), so every
# participant then runs Fast DDS.
secure=${DEMO_SECURE:-0}
# When the client joins: `start` (default) follows the map from its first tile, so it receives every
# version the server publishes over the whole demo; `late` joins once the robots have stopped (it then
# receives each region's current version and what follows).
client_joins=${DEMO_CLIENT_JOINS:-start}
# DEMO_SHARDS=N: N server processes share the map (docs/scaling.md); 1: one server.
shards=${DEMO_SHARDS:-1}
[[ $shards =~ ^[1-9][0-9]?$ ]] || { echo "demo: DEMO_SHARDS is a number of shards, 1 to 99"; exit 2; }
[[ $shards == 1 || $secure != 1 ]] || { echo "demo: DEMO_SHARDS > 1 does not run with DEMO_SECURE=1 yet (docs/scaling.md)"; exit 2; }
[[ $client_joins == start || $client_joins == late ]] || { echo "demo: DEMO_CLIENT_JOINS is start or late"; exit 2; }
sec_server=() sec_viewer=() sec_client=() sec_robot=()

rm -rf "$out"
mkdir -p "$out"
if [[ $secure == 1 ]]; then
  "$root/deploy/security/dnmap-pki.sh" init "$out/pki" --robots 3 --clients 2 > "$out/pki.log"
  sec_server=(--set security.enabled=true --set "security.dir=$out/pki" --set security.identity=server)
  sec_viewer=(--security "$out/pki" --identity client_1)
  sec_client=(--security "$out/pki" --identity client_0)
  sec_robot=(--security "$out/pki")  # each robot's identity is its robot id
fi
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; wait 2>/dev/null || true; }
trap cleanup EXIT
trap 'exit 143' TERM INT  # the EXIT trap then stops every process the demo started
start=$(date +%s)
say() { echo "[demo $(( $(date +%s) - start ))s] $*"; }

say "1/5 simulating the benchmark city and three robots ($scans scans each, 64 x 1024 beams)"
"$dnmap" sim --out "$out/city" --robots 3 --scans "$scans" --seed 1 --observed-range 50 | tail -n 1  # 50 m: data.max_range

if [[ $shards == 1 ]]; then
  say "2/5 starting dnmap-server (store $out/server.db, DDS domain $domain$([[ $secure == 1 ]] && echo ", DDS-Security with the PKI in $out/pki"))"
  "$server" --store "$out/server.db" --domain "$domain" --vendor fastdds --config "$server_config" \
    "${sec_server[@]}" > "$out/server.log" 2>&1 &
  pids+=($!)
  server_pids=($!)
  server_logs=("$out/server.log")
else
  # Shards (docs/scaling.md): one dnmap-server per shard, each with its own store, owning the regions that
  # rendezvous hashing gives its id; shard-0 publishes the shared model. Fast DDS and Cyclone DDS alternate.
  ids=$(seq -s, -f 'shard-%g' 0 $(( shards - 1 )))
  say "2/5 starting $shards dnmap-server shards ($ids; stores $out/server-K.db, DDS domain $domain)"
  server_logs=() server_pids=()
  for (( k = 0; k < shards; k++ )); do
    vendor=fastdds
    (( k % 2 == 1 )) && vendor=cyclonedds
    "$server" --store "$out/server-$k.db" --domain "$domain" --vendor "$vendor" --config "$server_config" \
      --set server.id="shard-$k" --set shards.ids="$ids" "${sec_server[@]}" > "$out/server-$k.log" 2>&1 &
    pids+=($!)
    server_pids+=($!)
    server_logs+=("$out/server-$k.log")
  done
fi

viewer_url=""
if [[ ${DEMO_VIEWER:-1} == 1 && -x $viewer ]]; then
  for port in "$viewer_port" 0; do  # 0: any free port when the usual one is taken
    "$viewer" --domain "$domain" --vendor fastdds --port "$port" "${sec_viewer[@]}" > "$out/viewer.log" 2>&1 &
    viewer_pid=$!
    for _ in $(seq 100); do
      grep -q "serving" "$out/viewer.log" 2>/dev/null && break
      kill -0 "$viewer_pid" 2>/dev/null || break
      sleep 0.1
    done
    viewer_url=$(grep -o 'http://[^ ]*' "$out/viewer.log" | head -n 1 || true)
    if [[ -n $viewer_url ]]; then pids+=("$viewer_pid"); break; fi
    kill "$viewer_pid" 2>/dev/null || true
  done
  if [[ -n $viewer_url ]]; then
    say "   viewer: open $viewer_url in a browser to watch the map grow (log $out/viewer.log)"
  else
    say "   viewer: did not start (see $out/viewer.log); the demo goes on without it"
  fi
fi

mesh_vendor=cyclonedds
[[ $secure == 1 ]] && mesh_vendor=fastdds
start_client() {
  "$client" mesh --out "$out/merged_mesh.ply" --domain "$domain" --vendor "$mesh_vendor" --wait-idle --settle 5 \
    --min-tiles 1 --timeout 1800 --query-bench "$query_points" "${sec_client[@]}" > "$out/client.json" \
    2> "$out/client.log" &
  client_pid=$!
  pids+=("$client_pid")
}
if [[ $client_joins == start ]]; then
  say "3/5 a client follows the map from its first tile; robots publish their scans at 2 Hz each"
  start_client
else
  say "3/5 robots publish their scans at 2 Hz each"
fi
robot_pids=()
for k in 0 1 2; do
  vendor=fastdds
  [[ $k == 2 && $secure != 1 ]] && vendor=cyclonedds
  "$client" robot --data "$out/city/robot_$k" --robot-id "robot_$k" --vendor "$vendor" --domain "$domain" \
    --rate 2 "${sec_robot[@]}" > "$out/robot_$k.json" 2> "$out/robot_$k.log" &
  robot_pids+=($!)
done
# A server that stopped (a bad configuration, a crash) ends the demo at once, with its log.
servers_alive() {
  local i
  for i in "${!server_pids[@]}"; do
    if ! kill -0 "${server_pids[$i]}" 2>/dev/null; then
      echo "demo: a server stopped: ${server_logs[$i]}"; tail -n 5 "${server_logs[$i]}"; return 1
    fi
  done
}
while kill -0 "${robot_pids[@]}" 2>/dev/null; do
  sleep 5
  servers_alive || exit 1
  for log in "${server_logs[@]}"; do
    say "   $(basename "$log" .log): $(grep 'status:' "$log" | tail -n 1 | sed 's/.*status: //')"
  done
done
for p in "${robot_pids[@]}"; do wait "$p" || { echo "demo: a robot failed: see $out/robot_*.log"; exit 1; }; done
cat "$out"/robot_*.json

say "4/5 the client follows the map until the server has finished training, then meshes it"
[[ $client_joins == late ]] && start_client
# Its progress, as it waits for the server (the log is the client's stderr).
while kill -0 "$client_pid" 2>/dev/null; do
  sleep 5
  servers_alive || exit 1
  [[ -s $out/client.log ]] && say "   client: $(tail -c 300 "$out/client.log" | tr '\r' '\n' | grep -v '^$' | tail -n 1)"
done
wait "$client_pid" || { echo "demo: the client failed: see $out/client.log"; cat "$out/client.log"; exit 1; }
cat "$out/client.json"

say "5/5 evaluating the merged mesh against the city's ground truth (observed surfaces)"
"$dnmap" eval "$out/merged_mesh.ply" --gt "$out/city/gt_observed.ply" --set eval.sample_count="$eval_samples" --json > "$out/eval.json"

status=0
python3 - "$out" "$min_fscore" "$max_chamfer" "$min_precision" "$client_joins" "$max_stream" <<'PY' || status=$?
import json, sys, glob
out, min_f, max_c, min_p = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
ev = json.load(open(f"{out}/eval.json"))
cl = json.load(open(f"{out}/client.json"))
sub = sum(json.load(open(p))["point_bytes"] for p in glob.glob(f"{out}/robot_*.json"))
f, c = ev["f_score"], ev["chamfer_l1_m"]
joined = {"start": "at the start", "late": "after the robots"}[sys.argv[5]]
max_stream = float(sys.argv[6])
stream = cl['bytes_streamed'] / max(cl['map_bytes'], 1)
print(f"\nmerged mesh        {out}/merged_mesh.ply ({cl['triangles']} triangles, {cl['tiles']} tiles)")
print(f"F-score            {100 * f:.2f} %   (threshold {100 * min_f:.0f} %, at 10 cm); precision {100 * ev['precision']:.1f} % (threshold {100 * min_p:.0f} %), recall {100 * ev['recall']:.1f} %")
print(f"Chamfer-L1         {100 * c:.2f} cm  (threshold {100 * max_c:.0f} cm); accuracy {ev['accuracy_cm']:.2f} cm, completion {ev['completion_cm']:.2f} cm")
print(f"map held           {cl['map_bytes'] / 1e6:.2f} MB of tiles for {sub / 1e6:.1f} MB of submaps received ({100 * cl['map_bytes'] / sub:.2f} %)")
if cl.get("paper_total_bytes"):
    print(f"                   {100 * cl['map_bytes'] / cl['paper_total_bytes']:.1f} % of the same tiles' size in the paper's count ({cl['paper_total_bytes'] / 1e6:.2f} MB Total)")
print(f"tiles streamed     {cl['bytes_streamed'] / 1e6:.2f} MB to a client that joined {joined} ({cl['snapshots_received']} snapshots, {cl['deltas_received']} deltas, {cl['delta_gaps']} gaps) for a final map of {cl['map_bytes'] / 1e6:.2f} MB: {stream:.2f}x (threshold {max_stream:.2f}x)")
print(f"client queries     {cl['queries_per_s'] / 1e6:.1f} M SDF/s, {cl['grad_queries_per_s'] / 1e6:.1f} M SDF+gradient/s")
print(f"logs and results   {out}/ (server*.log, robot_*.json, client.json, eval.json)")
robots = [json.load(open(p)) for p in glob.glob(f"{out}/robot_*.json")]
complete = all(r["accepted"] + r["duplicate"] == r["published"] and r["unanswered"] == 0 for r in robots)
print(f"submaps            {sum(r['accepted'] for r in robots)} accepted of {sum(r['published'] for r in robots)} published" + ("" if complete else " (INCOMPLETE)"))
ok = complete and f >= min_f and c <= max_c and ev["precision"] >= min_p and stream <= max_stream and cl["tiles_rejected"] == 0 and cl["tiles"] > 0
print("demo: PASS" if ok else "demo: FAIL (below the thresholds)")
sys.exit(0 if ok else 1)
PY
if [[ ${DEMO_HOLD:-0} == 1 && -n $viewer_url ]]; then
  say "the viewer stays at $viewer_url with the server running: Ctrl-C to stop"
  wait
fi
exit "$status"
