# The client SDK: follow tiles, query SDFs locally, publish submaps; and the dnmap-client tool.
add_library(dnmap_client STATIC tile_set.cpp tile_assembler.cpp)
target_include_directories(dnmap_client PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(dnmap_client PUBLIC dnmap_core PRIVATE dnmap_warnings)

# The parts that talk DDS need the transport (at least one vendor).
if(TARGET dnmap_wire)
  add_library(dnmap_client_dds STATIC tile_follower.cpp submap_publisher.cpp)
  target_link_libraries(dnmap_client_dds PUBLIC dnmap_client dnmap_wire PRIVATE dnmap_warnings)
endif()
if(TARGET dnmap_client_dds)
  add_executable(dnmap-client main.cpp)
  target_link_libraries(dnmap-client PRIVATE dnmap_client_dds dnmap_warnings)
  target_compile_definitions(dnmap-client PRIVATE DNMAP_DDS_PROFILE_DIR="${DNMAP_DDS_PROFILE_DIR}")
endif()
