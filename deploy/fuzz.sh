#!/usr/bin/env bash
# Bounded libFuzzer runs (clang, ASan + UBSan) of the tile envelope decoder and of submap validation.
# Builds only the fuzz targets, in BUILD_DIR (default: build-fuzz/); FUZZ_SECONDS per harness (30).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build_dir=${BUILD_DIR:-$root/build-fuzz}
seconds=${FUZZ_SECONDS:-30}
generator=()
command -v ninja >/dev/null && generator=(-G Ninja)
if [[ ! -f "$build_dir/CMakeCache.txt" ]]; then
  CC=clang CXX=clang++ cmake -S "$root" -B "$build_dir" "${generator[@]}" -DCMAKE_BUILD_TYPE=RelWithDebInfo \
    -DDNMAP_BUILD_FUZZERS=ON -DDNMAP_BUILD_TESTS=OFF -DDNMAP_BUILD_BENCHMARKS=OFF \
    -DDNMAP_WITH_FASTDDS=OFF -DDNMAP_WITH_CYCLONEDDS=OFF
fi
targets=(dnmap_fuzz_tile_decode dnmap_fuzz_submap_validate)
cmake --build "$build_dir" -j "${JOBS:-$(nproc)}" --target "${targets[@]}"
export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
for t in "${targets[@]}"; do
  corpus="$build_dir/corpus/$t"
  mkdir -p "$corpus"
  echo "fuzz: $t for $seconds s"
  "$build_dir/tests/fuzz/$t" "$corpus" -max_total_time="$seconds" -max_len=4096 -rss_limit_mb=2048 \
    -print_final_stats=1 2>&1 | tail -n 12
done
echo "fuzz: no crash"
