#!/usr/bin/env bash
# ThreadSanitizer run of the server's and the client's unit suites (issue 16): the prefetch worker, the
# store's concurrent writers, the tile set's snapshots under concurrent updates, the tile assembler
# (the trainer eviction test is an integration test, not here). Builds only those two suites (and what
# they link) in BUILD_DIR (default: build-tsan/), RelWithDebInfo with -fsanitize=thread, then runs each
# suite's binary; exits non-zero on any report or failed test. Extra arguments go to both binaries (e.g. --gtest_filter=SamplePrefetch.*).
# A documented subset, not the whole suite:
# - OpenMP runs with one thread: Debian's libgomp is not instrumented, so TSan cannot see its barriers and
#   reports every hand-over between an OpenMP team and the thread that reads its results (hundreds of
#   reports in the ray sampler and the optimiser with two threads, none with one). Our own threads (the
#   prefetch worker, the tests' writers and readers) still run concurrently.
# - No DDS suites: the vendors' libraries are not instrumented either.
# - tests/tsan.supp: only code we do not build (OpenNI2, loaded through PCL; libstdc++ 12's
#   atomic<shared_ptr>), each with its reason.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build_dir=${BUILD_DIR:-$root/build-tsan}
export TSAN_OPTIONS="suppressions=$root/tests/tsan.supp ${TSAN_OPTIONS:-}"  # the build runs the suites too (test discovery)
# Address-space randomisation off for everything TSan runs, where the kernel lets us (the flag is inherited):
# GCC 12's TSan cannot place its shadow memory beside a kernel's high-entropy ASLR (vm.mmap_rnd_bits > 28).
norand=()
setarch "$(uname -m)" -R true 2>/dev/null && norand=(setarch "$(uname -m)" -R)
BUILD_DIR="$build_dir" BUILD_TYPE=RelWithDebInfo BUILD_TARGETS="dnmap_server_tests dnmap_client_tests" \
  ${norand[@]+"${norand[@]}"} "$root/deploy/build.sh" -DDNMAP_SANITIZE_THREAD=ON -DDNMAP_BUILD_BENCHMARKS=OFF \
  -DDNMAP_BUILD_FUZZERS=OFF
export OMP_NUM_THREADS=1
export FASTRTPS_DEFAULT_PROFILES_FILE="$root/deploy/dds/fastdds-loopback.xml"
export CYCLONEDDS_URI="file://$root/deploy/dds/cyclonedds-loopback.xml"
status=0
for suite in dnmap_server_tests dnmap_client_tests; do
  echo "== tsan: $suite"
  start=$(date +%s)
  if (cd "$build_dir/tests" && ${norand[@]+"${norand[@]}"} "./$suite" "$@"); then
    echo "tsan: $suite clean ($(( $(date +%s) - start )) s)"
  else
    echo "tsan: $suite FAILED (a ThreadSanitizer report or a failed test above; exit 66 is TSan's)"
    status=1
  fi
done
exit $status
