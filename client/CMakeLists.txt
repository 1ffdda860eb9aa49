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

# dnmap-viewer (client/viewer/): region meshes to browsers over WebSocket (Boost.Beast, header-only),
# the page served from client/viewer/web and three.js from Debian's libjs-three. The library has no DDS,
# so the stream tests drive it with tiles of their own.
find_package(Boost 1.74 QUIET)
if(Boost_FOUND)
  find_package(Threads REQUIRED)
  add_library(dnmap_viewer STATIC viewer/mesh_codec.cpp viewer/region_mesher.cpp viewer/web_server.cpp
                                  viewer/viewer.cpp)
  target_include_directories(dnmap_viewer PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/viewer)
  target_link_libraries(dnmap_viewer PUBLIC dnmap_client Boost::boost Threads::Threads PRIVATE dnmap_warnings)
  set(DNMAP_VIEWER_WEB_DIR ${CMAKE_CURRENT_SOURCE_DIR}/viewer/web CACHE INTERNAL "")
  if(TARGET dnmap_client_dds)
    add_executable(dnmap-viewer viewer/main.cpp)
    target_link_libraries(dnmap-viewer PRIVATE dnmap_viewer dnmap_client_dds dnmap_warnings)
    target_compile_definitions(dnmap-viewer PRIVATE DNMAP_DDS_PROFILE_DIR="${DNMAP_DDS_PROFILE_DIR}"
                                                    DNMAP_VIEWER_WEB_DIR="${DNMAP_VIEWER_WEB_DIR}")
  endif()
else()
  message(STATUS "Boost not found: dnmap-viewer is not built (apt install libboost-dev)")
endif()
