#!/usr/bin/env bash
# One command on a fresh Debian machine: installs what is missing, builds, runs the whole test suite.
# DDS tests run over the loopback profiles in deploy/dds/ (set by ctest; the tests also load them explicitly).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
"$root/deploy/install-deps.sh"
"$root/deploy/build.sh"
build_dir=${BUILD_DIR:-$root/build}
export FASTRTPS_DEFAULT_PROFILES_FILE="$root/deploy/dds/fastdds-loopback.xml"
export CYCLONEDDS_URI="file://$root/deploy/dds/cyclonedds-loopback.xml"
ctest --test-dir "$build_dir" --output-on-failure -j "${JOBS:-$(nproc)}" --timeout 600 "$@"
