# Foundation smoke test: raw vendor APIs, one sample each way between the enabled vendors.
# Each vendor's endpoint is its own static library: the generated headers of both vendors are
# named Smoke.h, so their include directories must never meet in one target.
dnmap_idl_library(dnmap_smoke_idl ${CMAKE_CURRENT_SOURCE_DIR}/Smoke.idl)

add_executable(dnmap_dds_smoke_tests smoke_test.cpp)
target_link_libraries(dnmap_dds_smoke_tests PRIVATE GTest::gtest GTest::gtest_main dnmap_warnings dnmap_glue)
target_compile_definitions(dnmap_dds_smoke_tests PRIVATE
  DNMAP_DDS_PROFILE_DIR="${DNMAP_DDS_PROFILE_DIR}")
if(DNMAP_WITH_FASTDDS)
  add_library(dnmap_smoke_fastdds STATIC smoke_fastdds.cpp)
  target_link_libraries(dnmap_smoke_fastdds PRIVATE dnmap_smoke_idl_fastdds dnmap_warnings)
  target_link_libraries(dnmap_dds_smoke_tests PRIVATE dnmap_smoke_fastdds)
  target_compile_definitions(dnmap_dds_smoke_tests PRIVATE DNMAP_WITH_FASTDDS)
endif()
if(DNMAP_WITH_CYCLONEDDS)
  add_library(dnmap_smoke_cyclone STATIC smoke_cyclone.cpp)
  target_link_libraries(dnmap_smoke_cyclone PRIVATE dnmap_smoke_idl_cyclone dnmap_warnings)
  target_link_libraries(dnmap_dds_smoke_tests PRIVATE dnmap_smoke_cyclone)
  target_compile_definitions(dnmap_dds_smoke_tests PRIVATE DNMAP_WITH_CYCLONEDDS)
endif()
# Deliberately no profile environment: the code must load the loopback profiles itself.
gtest_discover_tests(dnmap_dds_smoke_tests PROPERTIES LABELS dds DISCOVERY_TIMEOUT 60)
