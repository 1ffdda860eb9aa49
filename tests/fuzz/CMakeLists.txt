# libFuzzer harnesses (clang only), with ASan and UBSan, one per decoder of untrusted bytes: the tile
# envelope, submap validation, the map decoders (.dnm and map delta), the shared model decoder, the
# client's tile assembly, the YAML configs (pipeline and server), the KITTI readers (scans, poses,
# calibration), the mesh readers (PLY, OBJ) and the scan readers (PCD, PLY through PCL).
# The core and the server sources they need come from one instrumented static library (the linker takes
# only the objects a harness reaches), so nothing else is instrumented. Seed corpora of real encodings:
# tests/fuzz/corpus/<harness>/ (committed), and for the map harnesses the encodings a harness writes when
# DNMAP_FUZZ_SEEDS names a folder.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "DNMAP_BUILD_FUZZERS needs clang: configure with CC=clang CXX=clang++")
endif()
set(fuzz_flags -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
# Eigen, the standard library and the CRC loop carry no coverage (coverage_ignorelist.txt says why).
set(fuzz_coverage_ignore -fsanitize-coverage-ignorelist=${CMAKE_CURRENT_SOURCE_DIR}/coverage_ignorelist.txt)
set(core_src ${PROJECT_SOURCE_DIR}/core/src)
# Seconds per harness under ctest -L fuzz (deploy/fuzz.sh sets it: it is what CI runs).
set(DNMAP_FUZZ_SECONDS 30 CACHE STRING "seconds each fuzz ctest entry fuzzes")

file(GLOB fuzz_core_sources CONFIGURE_DEPENDS ${core_src}/*.cpp)
# The server's configuration and the DDS set-up's keys (dds_keys.cpp needs no vendor) for the config harness.
add_library(dnmap_fuzz_core STATIC ${fuzz_core_sources} ${PROJECT_SOURCE_DIR}/server/server_config.cpp
                                   ${PROJECT_SOURCE_DIR}/idl/transport/src/dds_keys.cpp)
target_include_directories(dnmap_fuzz_core PRIVATE ${PROJECT_SOURCE_DIR}/core/include ${core_src}
                                                   ${PROJECT_SOURCE_DIR}/idl/transport/include
                                                   ${PROJECT_SOURCE_DIR}/server/include)
target_include_directories(dnmap_fuzz_core SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_compile_definitions(dnmap_fuzz_core PRIVATE ${PCL_DEFINITIONS})
target_compile_options(dnmap_fuzz_core PRIVATE -fsanitize=fuzzer-no-link,address,undefined
                       -fno-sanitize-recover=undefined -fno-omit-frame-pointer -Wno-unknown-pragmas
                       ${fuzz_coverage_ignore})
target_link_libraries(dnmap_fuzz_core PUBLIC Eigen3::Eigen PkgConfig::ZSTD yaml-cpp ${PCL_LIBRARIES} OpenMP::OpenMP_CXX
                      Threads::Threads)
target_compile_features(dnmap_fuzz_core PRIVATE cxx_std_20)

function(dnmap_fuzzer name max_len)
  add_executable(${name} ${ARGN})
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/core/include)
  target_compile_options(${name} PRIVATE ${fuzz_flags} ${fuzz_coverage_ignore})
  target_link_options(${name} PRIVATE ${fuzz_flags})
  target_link_libraries(${name} PRIVATE dnmap_warnings dnmap_fuzz_core)
  target_compile_features(${name} PRIVATE cxx_std_20)
  if(DNMAP_BUILD_TESTS)
    # A bounded run from the committed seeds (copied: libFuzzer adds what it finds to its corpus folder);
    # harnesses that write seeds of their own do that first. deploy/fuzz.sh runs these under CI.
    set(seeds ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name})
    set(work ${CMAKE_CURRENT_BINARY_DIR}/corpus/${name})
    add_test(NAME ${name}
      COMMAND sh -c "mkdir -p '${work}' && { [ ! -d '${seeds}' ] || cp -n '${seeds}'/* '${work}'/; } && \
DNMAP_FUZZ_SEEDS='${work}' '$<TARGET_FILE:${name}>' -runs=0 >/dev/null 2>&1; \
exec '$<TARGET_FILE:${name}>' '${work}' -max_total_time=${DNMAP_FUZZ_SECONDS} -max_len=${max_len} \
-rss_limit_mb=2048 -malloc_limit_mb=512 -print_final_stats=1")
    # One OpenMP thread: the decoders' parallel loops are no part of what a harness checks, and clang's
    # OpenMP runtime keeps an idle team spinning (200 ms after each parallel region), which stole the other
    # core from the harness beside it: two tile assembler runs side by side made 2.6x the executions with
    # it (docs/benchmarks.md, "Fuzzing").
    set_tests_properties(${name} PROPERTIES LABELS fuzz TIMEOUT 600
      ENVIRONMENT "OMP_NUM_THREADS=1;ASAN_OPTIONS=detect_leaks=1:abort_on_error=1;UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1")
  endif()
endfunction()

dnmap_fuzzer(dnmap_fuzz_tile_decode 4096 tile_decode_fuzz.cpp)
dnmap_fuzzer(dnmap_fuzz_submap_validate 4096 submap_validate_fuzz.cpp)
foreach(f map_decode map_delta shared_model)
  dnmap_fuzzer(dnmap_fuzz_${f} 32768 ${f}_fuzz.cpp)
endforeach()
dnmap_fuzzer(dnmap_fuzz_tile_assembler 4096 tile_assembler_fuzz.cpp ${PROJECT_SOURCE_DIR}/client/tile_assembler.cpp)
target_include_directories(dnmap_fuzz_tile_assembler PRIVATE ${PROJECT_SOURCE_DIR}/client/include
                                                             ${PROJECT_SOURCE_DIR}/idl/transport/include)  # the wire's types
dnmap_fuzzer(dnmap_fuzz_config 12288 config_fuzz.cpp)
target_include_directories(dnmap_fuzz_config PRIVATE ${PROJECT_SOURCE_DIR}/server/include
                                                     ${PROJECT_SOURCE_DIR}/idl/transport/include)
dnmap_fuzzer(dnmap_fuzz_kitti 4096 kitti_fuzz.cpp)
dnmap_fuzzer(dnmap_fuzz_mesh 4096 mesh_fuzz.cpp)
dnmap_fuzzer(dnmap_fuzz_point_cloud 4096 point_cloud_fuzz.cpp)

# Submap conversion from each vendor's received sample (the transport backends' conversions, fed by each
# vendor's own deserializer). Each vendor's half in a library of its own: both generate a dnmap.h.
set(wire_halves)
set(wire_defs)
foreach(vendor fastdds cyclone)
  if(TARGET dnmap_idl_${vendor})
    add_library(dnmap_fuzz_submap_wire_${vendor} STATIC submap_wire_${vendor}.cpp)
    target_include_directories(dnmap_fuzz_submap_wire_${vendor} PRIVATE ${PROJECT_SOURCE_DIR}/core/include
      ${PROJECT_SOURCE_DIR}/idl/transport/include ${PROJECT_SOURCE_DIR}/idl/transport/src)
    target_compile_options(dnmap_fuzz_submap_wire_${vendor} PRIVATE
      -fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer
      ${fuzz_coverage_ignore})
    target_link_libraries(dnmap_fuzz_submap_wire_${vendor} PRIVATE dnmap_idl_${vendor} Eigen3::Eigen)
    target_compile_features(dnmap_fuzz_submap_wire_${vendor} PRIVATE cxx_std_20)
    list(APPEND wire_halves dnmap_fuzz_submap_wire_${vendor})
  endif()
endforeach()
if(wire_halves)
  dnmap_fuzzer(dnmap_fuzz_submap_wire 4096 submap_wire_fuzz.cpp)
  target_link_libraries(dnmap_fuzz_submap_wire PRIVATE ${wire_halves})
  if(TARGET dnmap_idl_fastdds)
    target_compile_definitions(dnmap_fuzz_submap_wire PRIVATE DNMAP_FUZZ_FASTDDS)
  endif()
  if(TARGET dnmap_idl_cyclone)
    target_compile_definitions(dnmap_fuzz_submap_wire PRIVATE DNMAP_FUZZ_CYCLONEDDS)
  endif()
endif()
