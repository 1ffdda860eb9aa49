#!/usr/bin/env bash
# Bounded libFuzzer runs (clang, ASan + UBSan) of every decoder a client or server runs on wire bytes: the
# tile envelope, submap validation, the .dnm map and map delta decoders, the shared model decoder and the
# client's tile assembly. Builds only the fuzz targets, in BUILD_DIR (default: build-fuzz/); FUZZ_SECONDS
# per harness (30); FUZZ_TARGETS to run a subset. The map harnesses seed their corpus with real encodings
# (DNMAP_FUZZ_SEEDS) the first time; any allocation above 512 MB is a failure (-malloc_limit_mb).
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
read -r -a targets <<< "${FUZZ_TARGETS:-dnmap_fuzz_tile_decode dnmap_fuzz_submap_validate dnmap_fuzz_map_decode dnmap_fuzz_map_delta dnmap_fuzz_shared_model dnmap_fuzz_tile_assembler}"
cmake --build "$build_dir" -j "${JOBS:-$(nproc)}" --target "${targets[@]}"
export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
for t in "${targets[@]}"; do
  corpus="$build_dir/corpus/$t"
  exe="$build_dir/tests/fuzz/$t"
  max_len=4096
  case $t in dnmap_fuzz_map_decode | dnmap_fuzz_map_delta | dnmap_fuzz_shared_model) max_len=32768 ;; esac
  if [[ ! -d "$corpus" ]]; then
    mkdir -p "$corpus"
    DNMAP_FUZZ_SEEDS="$corpus" "$exe" -runs=0 >/dev/null 2>&1 || true  # harnesses without seeds write none
  fi
  echo "fuzz: $t for $seconds s ($(ls "$corpus" | wc -l) corpus files)"
  "$exe" "$corpus" -max_total_time="$seconds" -max_len="$max_len" -rss_limit_mb=2048 -malloc_limit_mb=512 \
    -print_final_stats=1 2>&1 | tail -n 12
done
echo "fuzz: no crash"
