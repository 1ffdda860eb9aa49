# The wire: IDL types generated for each enabled vendor, and the transport library over them.
dnmap_idl_library(dnmap_idl ${CMAKE_CURRENT_SOURCE_DIR}/dnmap.idl)

# Public headers of the transport (no vendor header is reachable from them), QoS presets and helpers.
add_library(dnmap_wire_common STATIC transport/src/qos.cpp)
target_include_directories(dnmap_wire_common PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/transport/include)
target_link_libraries(dnmap_wire_common PUBLIC dnmap_core PRIVATE dnmap_warnings)

# Each backend in its own library: both vendors generate a header named dnmap.h.
set(backends)
if(DNMAP_WITH_FASTDDS)
  add_library(dnmap_wire_fastdds STATIC transport/src/fastdds_backend.cpp)
  target_link_libraries(dnmap_wire_fastdds PRIVATE dnmap_wire_common dnmap_idl_fastdds dnmap_warnings)
  list(APPEND backends dnmap_wire_fastdds)
endif()
if(DNMAP_WITH_CYCLONEDDS)
  add_library(dnmap_wire_cyclone STATIC transport/src/cyclone_backend.cpp)
  target_link_libraries(dnmap_wire_cyclone PRIVATE dnmap_wire_common dnmap_idl_cyclone dnmap_warnings)
  # DDS-Security: Cyclone loads its builtin plugins by path at run time (Debian: libddsc0debian/).
  target_compile_definitions(dnmap_wire_cyclone PRIVATE
    DNMAP_CYCLONE_SECURITY_AUTH="$<TARGET_FILE:CycloneDDS::dds_security_auth>"
    DNMAP_CYCLONE_SECURITY_AC="$<TARGET_FILE:CycloneDDS::dds_security_ac>"
    DNMAP_CYCLONE_SECURITY_CRYPTO="$<TARGET_FILE:CycloneDDS::dds_security_crypto>")
  list(APPEND backends dnmap_wire_cyclone)
endif()

# The library the server, the client and the tools link: picks a backend at run time.
add_library(dnmap_wire STATIC transport/src/participant.cpp transport/src/submap_link.cpp)
target_link_libraries(dnmap_wire PUBLIC dnmap_wire_common PRIVATE ${backends} dnmap_warnings)
if(DNMAP_WITH_FASTDDS)
  target_compile_definitions(dnmap_wire PRIVATE DNMAP_WITH_FASTDDS)
endif()
if(DNMAP_WITH_CYCLONEDDS)
  target_compile_definitions(dnmap_wire PRIVATE DNMAP_WITH_CYCLONEDDS)
endif()

# Throughput benchmark between two participants over the loopback profiles.
if(DNMAP_BUILD_BENCHMARKS)
  add_executable(dnmap_wire_bench tools/wire_bench.cpp)
  target_link_libraries(dnmap_wire_bench PRIVATE dnmap_wire dnmap_warnings)
  target_compile_definitions(dnmap_wire_bench PRIVATE DNMAP_DDS_PROFILE_DIR="${DNMAP_DDS_PROFILE_DIR}")
endif()
