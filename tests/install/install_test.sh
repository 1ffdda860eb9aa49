#!/usr/bin/env bash
# cmake --install into a fresh prefix, then a robot's own project (tests/install/consumer) finds the SDK
# with find_package(dnmap), builds and runs against the installed dnmap-server: submaps in, a tile out,
# the SDF queried. The server and the consumer run from the prefix alone (profiles, shipped model).
# Env: BUILD_DIR (the build tree), SOURCE_DIR, DOMAIN (DDS domain), VENDOR (default fastdds).
set -euo pipefail
: "${BUILD_DIR:?}" "${SOURCE_DIR:?}"
domain=${DOMAIN:-212}
vendor=${VENDOR:-fastdds}
work=$(mktemp -d "${TMPDIR:-/tmp}/dnmap_install_test.XXXXXX")
server_pid=
cleanup() {
  if [[ -n "$server_pid" ]]; then kill "$server_pid" 2>/dev/null || true; wait "$server_pid" 2>/dev/null || true; fi
  rm -rf "$work"
}
trap cleanup EXIT
prefix="$work/prefix"
fail() { echo "install_test: FAIL: $*"; [[ -f "$work/server.log" ]] && tail -20 "$work/server.log"; exit 1; }

cmake --install "$BUILD_DIR" --prefix "$prefix" > "$work/install.log" || fail "cmake --install"
for f in bin/dnmap bin/dnmap-server bin/dnmap-client include/dnmap/types.hpp \
         include/dnmap/transport/transport.hpp include/dnmap/client/tile_follower.hpp \
         include/dnmap/client/submap_publisher.hpp include/dnmap/client/tile_set.hpp \
         share/dnmap/dds/fastdds-loopback.xml share/dnmap/dds/cyclonedds-loopback.xml \
         share/dnmap/dds/fastdds-lan.xml share/dnmap/dds/cyclonedds-lan.xml \
         share/dnmap/models/shared-model.dnsm share/dnmap/config/demo-server.yaml \
         lib/cmake/dnmap/dnmapConfig.cmake lib/cmake/dnmap/dnmapConfigVersion.cmake; do
  [[ -e "$prefix/$f" ]] || fail "$f is not installed"
done
echo "install_test: $(grep -c Installing "$work/install.log") files installed into the prefix"

# The vendors' own variables would point at the source tree's profiles: the prefix must do without them.
unset FASTRTPS_DEFAULT_PROFILES_FILE CYCLONEDDS_URI ROS_DOMAIN_ID
launcher=()
command -v ccache >/dev/null && launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
generator=()
command -v ninja >/dev/null && generator=(-G Ninja)
cmake -S "$SOURCE_DIR/tests/install/consumer" -B "$work/consumer" "${generator[@]}" -DCMAKE_BUILD_TYPE=Release \
      -DCMAKE_PREFIX_PATH="$prefix" "${launcher[@]}" > "$work/consumer-configure.log" 2>&1 \
  || { cat "$work/consumer-configure.log"; fail "find_package(dnmap) from the prefix"; }
cmake --build "$work/consumer" > "$work/consumer-build.log" 2>&1 \
  || { cat "$work/consumer-build.log"; fail "building the consumer"; }

"$prefix/bin/dnmap-server" --store "$work/store.db" --vendor "$vendor" --domain "$domain" \
  --set update.iterations=300 --set update.refine_iterations=0 --set server.status_period=0.5 \
  2> "$work/server.log" &
server_pid=$!
"$work/consumer/dnmap_consumer" "$vendor" "$domain" || fail "the consumer"
kill "$server_pid"; wait "$server_pid" || true; server_pid=
grep -q "profile $prefix/share/dnmap/dds/${vendor}-loopback.xml" "$work/server.log" || fail "the server did not use the installed profiles"
grep -q "$prefix/share/dnmap/models/shared-model.dnsm" "$work/server.log" \
  || fail "the server did not load the installed model"
echo "install_test: PASS"
