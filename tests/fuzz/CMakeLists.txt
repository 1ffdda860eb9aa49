# libFuzzer harnesses (clang only): the tile decoder and submap validation, with ASan and UBSan.
# They compile the few core sources they need directly, so nothing else is instrumented.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "DNMAP_BUILD_FUZZERS needs clang: configure with CC=clang CXX=clang++")
endif()
set(fuzz_flags -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
set(core_src ${PROJECT_SOURCE_DIR}/core/src)

function(dnmap_fuzzer name)
  add_executable(${name} ${ARGN})
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/core/include)
  target_compile_options(${name} PRIVATE ${fuzz_flags})
  target_link_options(${name} PRIVATE ${fuzz_flags})
  target_link_libraries(${name} PRIVATE dnmap_warnings Eigen3::Eigen)
  target_compile_features(${name} PRIVATE cxx_std_20)
  if(DNMAP_BUILD_TESTS)
    # Bounded run (30 s) under ctest -L fuzz; deploy/fuzz.sh is what CI runs.
    add_test(NAME ${name}
      COMMAND ${CMAKE_COMMAND} -E env ASAN_OPTIONS=detect_leaks=1
              $<TARGET_FILE:${name}> -max_total_time=30 -rss_limit_mb=2048 -max_len=4096)
    set_tests_properties(${name} PROPERTIES LABELS fuzz TIMEOUT 120)
  endif()
endfunction()

dnmap_fuzzer(dnmap_fuzz_tile_decode tile_decode_fuzz.cpp ${core_src}/tile_codec.cpp ${core_src}/crc32c.cpp)
dnmap_fuzzer(dnmap_fuzz_submap_validate submap_validate_fuzz.cpp ${core_src}/submap.cpp)
