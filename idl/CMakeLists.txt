# The wire: its types as plain C++ (messages.hpp, ros2_messages.hpp), the IDL types generated for each
# enabled vendor, and the transport library over them.

# Public headers of the transport (no vendor header is reachable from them): for the backends, and for
# the server's library, which works with the wire's plain types and builds without a DDS vendor.
add_library(dnmap_wire_common INTERFACE)
target_include_directories(dnmap_wire_common INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/transport/include)
target_link_libraries(dnmap_wire_common INTERFACE dnmap_core)
# Installed whether or not a vendor is: the client SDK's headers include them.
install(FILES transport/include/dnmap/transport/messages.hpp transport/include/dnmap/transport/ros2_messages.hpp
        DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/dnmap/transport)
if(NOT DNMAP_WITH_FASTDDS AND NOT DNMAP_WITH_CYCLONEDDS)
  return()
endif()

dnmap_idl_library(dnmap_idl ${CMAKE_CURRENT_SOURCE_DIR}/dnmap.idl)
# ROS 2's own message types (sensor_msgs PointCloud2, tf2_msgs TFMessage), for ingest without a bridge.
dnmap_idl_library(dnmap_ros_idl ${CMAKE_CURRENT_SOURCE_DIR}/ros2.idl)

# Each backend in its own library: both vendors generate a header named dnmap.h.
set(backends)
if(DNMAP_WITH_FASTDDS)
  add_library(dnmap_wire_fastdds STATIC transport/src/fastdds_backend.cpp)
  target_link_libraries(dnmap_wire_fastdds PRIVATE dnmap_wire_common dnmap_idl_fastdds dnmap_ros_idl_fastdds
                                                   dnmap_warnings)
  list(APPEND backends dnmap_wire_fastdds)
endif()
if(DNMAP_WITH_CYCLONEDDS)
  add_library(dnmap_wire_cyclone STATIC transport/src/cyclone_backend.cpp)
  target_link_libraries(dnmap_wire_cyclone PRIVATE dnmap_wire_common dnmap_idl_cyclone dnmap_ros_idl_cyclone
                                                   dnmap_warnings)
  # DDS-Security: Cyclone loads its builtin plugins by path at run time (Debian: libddsc0debian/).
  target_compile_definitions(dnmap_wire_cyclone PRIVATE
    DNMAP_CYCLONE_SECURITY_AUTH="$<TARGET_FILE:CycloneDDS::dds_security_auth>"
    DNMAP_CYCLONE_SECURITY_AC="$<TARGET_FILE:CycloneDDS::dds_security_ac>"
    DNMAP_CYCLONE_SECURITY_CRYPTO="$<TARGET_FILE:CycloneDDS::dds_security_crypto>")
  list(APPEND backends dnmap_wire_cyclone)
endif()

# The library the server, the client and the tools link (dnmap::transport when installed): QoS presets,
# the submap protocol, and a backend picked at run time. Shared, so the vendors stay private to it.
add_library(dnmap_wire SHARED transport/src/participant.cpp transport/src/submap_link.cpp transport/src/qos.cpp
                              transport/src/dds_config.cpp transport/src/dds_keys.cpp)
set_target_properties(dnmap_wire PROPERTIES EXPORT_NAME transport OUTPUT_NAME dnmap_transport
  VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR}.${PROJECT_VERSION_MINOR})
target_include_directories(dnmap_wire PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/transport/include>
                                             $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(dnmap_wire PUBLIC dnmap_core PRIVATE ${backends} dnmap_wire_common dnmap_warnings)
# Installed programs find <prefix>/share/dnmap/dds; the build tree falls back to the source's deploy/dds.
target_compile_definitions(dnmap_wire PRIVATE DNMAP_DDS_PROFILE_DIR="${DNMAP_DDS_PROFILE_DIR}")
install(TARGETS dnmap_wire EXPORT dnmapTargets)
install(DIRECTORY transport/include/dnmap DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} FILES_MATCHING PATTERN "*.hpp"
        PATTERN "*messages.hpp" EXCLUDE)
if(DNMAP_WITH_FASTDDS)
  target_compile_definitions(dnmap_wire PRIVATE DNMAP_WITH_FASTDDS)
endif()
if(DNMAP_WITH_CYCLONEDDS)
  target_compile_definitions(dnmap_wire PRIVATE DNMAP_WITH_CYCLONEDDS)
endif()

# The programs' DDS options (CLI11; private to the programs, not installed).
add_library(dnmap_dds_cli STATIC transport/cli/dds_cli.cpp)
target_include_directories(dnmap_dds_cli PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/transport/cli/include)
target_link_libraries(dnmap_dds_cli PUBLIC dnmap_wire dnmap_cli_support CLI11::CLI11 PRIVATE dnmap_warnings dnmap_glue)

# Throughput benchmark between two participants over the loopback profiles.
if(DNMAP_BUILD_BENCHMARKS)
  add_executable(dnmap_wire_bench tools/wire_bench.cpp)
  target_link_libraries(dnmap_wire_bench PRIVATE dnmap_wire dnmap_dds_cli dnmap_cli_support dnmap_warnings)
endif()
