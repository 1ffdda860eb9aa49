#!/usr/bin/env bash
# Bounded libFuzzer runs (clang, ASan + UBSan) of every decoder of untrusted bytes: the tile envelope,
# submap validation, the submaps received from either DDS vendor (their own deserializers, then the
# backends' conversion), the .dnm map and map delta decoders, the shared model decoder, the client's tile
# assembly, the YAML configs, the KITTI readers, the mesh readers and the PCD/PLY scan readers. They run as
# the fuzz ctest entries of tests/fuzz/CMakeLists.txt (`ctest -L fuzz`), each from its committed seed
# corpus (tests/fuzz/corpus/<harness>/, plus the encodings the map harnesses write), as many at once as
# there are cores. Builds only the fuzz targets, in BUILD_DIR (default: build-fuzz/); FUZZ_SECONDS per
# harness (20); FUZZ_TARGETS to run a subset. Any allocation above 512 MB is a failure (-malloc_limit_mb).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build_dir=${BUILD_DIR:-$root/build-fuzz}
seconds=${FUZZ_SECONDS:-20}
generator=()
[[ -f "$build_dir/CMakeCache.txt" ]] || { command -v ninja >/dev/null && generator=(-G Ninja); }
launcher=()
command -v ccache >/dev/null && launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DCMAKE_C_COMPILER_LAUNCHER=ccache)
# Tests on (the fuzz entries are test entries), the rest of the suite is configured but never built here;
# both DDS vendors on for their generated types (the submap conversion harness), nothing else of them built.
CC=clang CXX=clang++ cmake -S "$root" -B "$build_dir" "${generator[@]}" "${launcher[@]}" -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DDNMAP_BUILD_FUZZERS=ON -DDNMAP_BUILD_TESTS=ON -DDNMAP_BUILD_BENCHMARKS=OFF \
  -DDNMAP_WITH_FASTDDS=ON -DDNMAP_WITH_CYCLONEDDS=ON -DDNMAP_FUZZ_SECONDS="$seconds" >/dev/null
all="dnmap_fuzz_tile_decode dnmap_fuzz_submap_validate dnmap_fuzz_submap_wire dnmap_fuzz_map_decode \
dnmap_fuzz_map_delta dnmap_fuzz_shared_model dnmap_fuzz_tile_assembler dnmap_fuzz_config dnmap_fuzz_kitti \
dnmap_fuzz_mesh dnmap_fuzz_point_cloud"
read -r -a targets <<< "${FUZZ_TARGETS:-$all}"
cmake --build "$build_dir" -j "${JOBS:-$(nproc)}" --target "${targets[@]}"
regex="^($(IFS='|'; echo "${targets[*]}"))\$"
echo "fuzz: ${#targets[@]} harnesses for $seconds s each, $(nproc) at a time"
status=0
ctest --test-dir "$build_dir" -L fuzz -R "$regex" -j "$(nproc)" --output-on-failure || status=$?
# Executions per harness, from libFuzzer's final statistics.
log="$build_dir/Testing/Temporary/LastTest.log"
if [[ -f "$log" ]]; then
  awk '/^[0-9]+\/[0-9]+ Test: /{name=$3} /stat::number_of_executed_units/{print "fuzz: " name ": " $2 " executions"}' "$log"
fi
[[ $status -eq 0 ]] && echo "fuzz: no crash"
exit "$status"
