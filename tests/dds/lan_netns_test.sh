#!/usr/bin/env bash
# The shipped LAN profiles between two "hosts": two network namespaces of this test's own joined by a
# veth pair (192.0.2.1 and 192.0.2.2, a documentation range that exists only inside them), discovery by
# multicast on that link. A dnmap-server (Fast DDS) in one, robots (Cyclone DDS, then Fast DDS) in the other,
# all with --dds-profile lan and ROS_DOMAIN_ID: every submap accepted. Needs root (ip netns); exits 77
# (skipped) without it. Env: BUILD_DIR.
set -euo pipefail
: "${BUILD_DIR:?}"
if [[ $(id -u) -ne 0 ]] || ! command -v ip >/dev/null; then echo "lan_netns_test: needs root and ip: skipped"; exit 77; fi
a=dnmap_lan_a_$$ b=dnmap_lan_b_$$
work=$(mktemp -d "${TMPDIR:-/tmp}/dnmap_lan_test.XXXXXX")
server_pid=
cleanup() {
  [[ -n "$server_pid" ]] && { kill "$server_pid" 2>/dev/null || true; wait "$server_pid" 2>/dev/null || true; }
  ip netns del "$a" 2>/dev/null || true
  ip netns del "$b" 2>/dev/null || true
  rm -rf "$work"
}
trap cleanup EXIT
if ! ip netns add "$a" 2>/dev/null; then echo "lan_netns_test: cannot create a network namespace: skipped"; exit 77; fi
ip netns add "$b"
ip link add "va$$" netns "$a" type veth peer name "vb$$" netns "$b"
for side in "$a:va$$:192.0.2.1" "$b:vb$$:192.0.2.2"; do
  IFS=: read -r ns dev addr <<< "$side"
  ip -n "$ns" link set lo up
  ip -n "$ns" addr add "$addr/24" dev "$dev"
  ip -n "$ns" link set "$dev" up multicast on
  ip -n "$ns" route add 224.0.0.0/4 dev "$dev"
done
unset FASTRTPS_DEFAULT_PROFILES_FILE CYCLONEDDS_URI
export ROS_DOMAIN_ID=217
"$BUILD_DIR/core/dnmap" sim --out "$work/city" --robots 1 --scans 2 --beams 16 --columns 256 --blocks 1 --seed 4 \
  > /dev/null 2>&1
ip netns exec "$a" "$BUILD_DIR/server/dnmap-server" --store "$work/s.db" --vendor fastdds --dds-profile lan \
  --set update.iterations=20 --set update.refine_iterations=0 2> "$work/server.log" &
server_pid=$!
status=0
for vendor in cyclonedds fastdds; do
  out=$(ip netns exec "$b" "$BUILD_DIR/client/dnmap-client" robot --data "$work/city/robot_0" --robot-id "lan_$vendor" \
        --vendor "$vendor" --dds-profile lan --rate 0 --timeout 40 2> "$work/robot_$vendor.log") || true
  echo "$vendor robot: $out"
  if ! python3 -c 'import json,sys; j=json.loads(sys.argv[1]); sys.exit(0 if j["accepted"] == 2 else 1)' "$out"; then
    echo "FAILED: the $vendor robot's submaps were not all accepted across the link"; cat "$work/robot_$vendor.log"
    status=1
  fi
done
grep -q "domain 217 (ROS_DOMAIN_ID), profile .*fastdds-lan.xml" "$work/server.log" \
  || { echo "FAILED: the server did not report the LAN profile on domain 217"; status=1; }
[[ $status -eq 0 ]] && echo "lan_netns_test: PASS" || tail -5 "$work/server.log"
exit $status
