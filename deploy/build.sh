#!/usr/bin/env bash
# Configures and builds DNMap into BUILD_DIR (default: build/), Release, both DDS vendors.
# Extra arguments are passed to cmake's configure step (e.g. -DDNMAP_WITH_CYCLONEDDS=OFF); BUILD_TARGETS
# (space-separated) builds only those targets and what they need.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build_dir=${BUILD_DIR:-$root/build}
jobs=${JOBS:-$(nproc)}
generator=()
command -v ninja >/dev/null && generator=(-G Ninja)
if [[ ! -f "$build_dir/CMakeCache.txt" ]]; then
  cmake -S "$root" -B "$build_dir" "${generator[@]}" -DCMAKE_BUILD_TYPE="${BUILD_TYPE:-Release}" "$@"
elif [[ $# -gt 0 ]]; then
  cmake "$build_dir" "$@"
fi
targets=()
[[ -n ${BUILD_TARGETS:-} ]] && read -r -a targets <<< "$BUILD_TARGETS"
cmake --build "$build_dir" -j "$jobs" ${targets[@]+--target "${targets[@]}"}
