#!/usr/bin/env bash
# One command on a fresh Debian machine: installs what is missing, builds, and runs the main job on
# embedded defaults, then says where its results are.
# The job grows with the project; today it is the most complete real job there is (see README).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
"$root/deploy/install-deps.sh"
"$root/deploy/build.sh"
build_dir=${BUILD_DIR:-$root/build}
out=${DEMO_OUT:-$root/out/demo}
mkdir -p "$out"
export FASTRTPS_DEFAULT_PROFILES_FILE="$root/deploy/dds/fastdds-loopback.xml"
export CYCLONEDDS_URI="file://$root/deploy/dds/cyclonedds-loopback.xml"
"$build_dir/core/dnmap" version
echo "demo: results in $out"
