# libFuzzer harnesses (clang only), with ASan and UBSan: the tile envelope decoder, submap validation,
# the map decoders (.dnm and map delta), the shared model decoder and the client's tile assembly. They
# compile the core sources they need directly (one instrumented object library), so nothing else is
# instrumented. Each map fuzzer writes its seed corpus of real encodings when DNMAP_FUZZ_SEEDS names a
# folder (deploy/fuzz.sh does that first).
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "DNMAP_BUILD_FUZZERS needs clang: configure with CC=clang CXX=clang++")
endif()
set(fuzz_flags -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
set(core_src ${PROJECT_SOURCE_DIR}/core/src)

# The map decoders and what they reach (the baked map, its query engine, the octree, the shared model).
add_library(dnmap_fuzz_core OBJECT
  ${core_src}/map_file.cpp ${core_src}/tile_delta.cpp ${core_src}/tile_codec.cpp ${core_src}/baked_map.cpp
  ${core_src}/baked_query.cpp ${core_src}/engine.cpp ${core_src}/feature_octree.cpp ${core_src}/neural_map.cpp
  ${core_src}/model_config.cpp ${core_src}/crc32c.cpp)
target_include_directories(dnmap_fuzz_core PRIVATE ${PROJECT_SOURCE_DIR}/core/include ${core_src})
target_compile_options(dnmap_fuzz_core PRIVATE -fsanitize=fuzzer-no-link,address,undefined
                       -fno-sanitize-recover=undefined -fno-omit-frame-pointer -Wno-unknown-pragmas)
target_link_libraries(dnmap_fuzz_core PRIVATE Eigen3::Eigen PkgConfig::ZSTD)
target_compile_features(dnmap_fuzz_core PRIVATE cxx_std_20)

function(dnmap_fuzzer name max_len)
  add_executable(${name} ${ARGN})
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/core/include)
  target_compile_options(${name} PRIVATE ${fuzz_flags})
  target_link_options(${name} PRIVATE ${fuzz_flags})
  target_link_libraries(${name} PRIVATE dnmap_warnings Eigen3::Eigen)
  target_compile_features(${name} PRIVATE cxx_std_20)
  set_target_properties(${name} PROPERTIES DNMAP_FUZZ_MAX_LEN ${max_len})
  if(DNMAP_BUILD_TESTS)
    # Bounded run (30 s) under ctest -L fuzz; deploy/fuzz.sh is what CI runs.
    add_test(NAME ${name}
      COMMAND ${CMAKE_COMMAND} -E env ASAN_OPTIONS=detect_leaks=1
              $<TARGET_FILE:${name}> -max_total_time=30 -rss_limit_mb=2048 -malloc_limit_mb=512 -max_len=${max_len})
    set_tests_properties(${name} PROPERTIES LABELS fuzz TIMEOUT 120)
  endif()
endfunction()

dnmap_fuzzer(dnmap_fuzz_tile_decode 4096 tile_decode_fuzz.cpp ${core_src}/tile_codec.cpp ${core_src}/crc32c.cpp)
dnmap_fuzzer(dnmap_fuzz_submap_validate 4096 submap_validate_fuzz.cpp ${core_src}/submap.cpp)
foreach(f map_decode map_delta shared_model)
  dnmap_fuzzer(dnmap_fuzz_${f} 32768 ${f}_fuzz.cpp $<TARGET_OBJECTS:dnmap_fuzz_core>)
  target_link_libraries(dnmap_fuzz_${f} PRIVATE PkgConfig::ZSTD)
endforeach()
dnmap_fuzzer(dnmap_fuzz_tile_assembler 4096 tile_assembler_fuzz.cpp ${PROJECT_SOURCE_DIR}/client/tile_assembler.cpp
             $<TARGET_OBJECTS:dnmap_fuzz_core>)
target_include_directories(dnmap_fuzz_tile_assembler PRIVATE ${PROJECT_SOURCE_DIR}/client)
target_link_libraries(dnmap_fuzz_tile_assembler PRIVATE PkgConfig::ZSTD)
