# The client SDK (dnmap::client when installed): hold tiles and query SDFs locally (tile set, assembler),
# and, with a DDS vendor, follow the tiles a server publishes and publish submaps; and the dnmap-client tool.
# Public headers under include/dnmap/client/, as they are installed.
set(DNMAP_CLIENT_HEADERS include/dnmap/client/tile_set.hpp include/dnmap/client/tile_assembler.hpp)
set(DNMAP_CLIENT_SOURCES tile_set.cpp tile_assembler.cpp)
if(TARGET dnmap_wire)
  list(APPEND DNMAP_CLIENT_HEADERS include/dnmap/client/tile_follower.hpp include/dnmap/client/submap_publisher.hpp
                                   include/dnmap/client/client_config.hpp)
  list(APPEND DNMAP_CLIENT_SOURCES tile_follower.cpp submap_publisher.cpp client_config.cpp)
endif()
add_library(dnmap_client SHARED ${DNMAP_CLIENT_SOURCES})
set_target_properties(dnmap_client PROPERTIES EXPORT_NAME client
  VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR}.${PROJECT_VERSION_MINOR})
# <dnmap/client/...> in the build tree and installed.
target_include_directories(dnmap_client PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
                                               $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
# The wire's plain types (dnmap/transport/messages.hpp; idl/ installs them with or without a vendor).
target_link_libraries(dnmap_client PUBLIC dnmap_core $<BUILD_INTERFACE:dnmap_wire_common> PRIVATE dnmap_warnings)
if(TARGET dnmap_wire)
  target_link_libraries(dnmap_client PUBLIC dnmap_wire)
  set(DNMAP_CLIENT_HAS_DDS ON)
endif()
install(TARGETS dnmap_client EXPORT dnmapTargets)
install(FILES ${DNMAP_CLIENT_HEADERS} DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/dnmap/client)

if(DNMAP_CLIENT_HAS_DDS)
  add_executable(dnmap-client main.cpp)
  target_link_libraries(dnmap-client PRIVATE dnmap_client dnmap_dds_cli dnmap_cli_support dnmap_warnings dnmap_glue
                                            nlohmann_json::nlohmann_json)
  install(TARGETS dnmap-client)
endif()
# dnmap-viewer (client/viewer/): region meshes to browsers over WebSocket (Boost.Beast, header-only),
# the page served from client/viewer/web and three.js from Debian's libjs-three. The library has no DDS,
# so the stream tests drive it with tiles of their own.
find_package(Boost 1.74 QUIET)
if(Boost_FOUND)
  find_package(Threads REQUIRED)
  add_library(dnmap_viewer STATIC viewer/mesh_codec.cpp viewer/region_mesher.cpp viewer/web_server.cpp
                                  viewer/viewer.cpp)
  target_include_directories(dnmap_viewer PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/viewer/include)
  # Boost.Beast stays behind the web server's interface: no public header includes Boost.
  target_link_libraries(dnmap_viewer PUBLIC dnmap_client Threads::Threads
                                     PRIVATE dnmap_warnings Boost::boost nlohmann_json::nlohmann_json)
  set(DNMAP_VIEWER_WEB_DIR ${CMAKE_CURRENT_SOURCE_DIR}/viewer/web CACHE INTERNAL "")
  if(DNMAP_CLIENT_HAS_DDS)
    add_executable(dnmap-viewer viewer/main.cpp)
    target_link_libraries(dnmap-viewer PRIVATE dnmap_viewer dnmap_client dnmap_dds_cli dnmap_cli_support dnmap_warnings dnmap_glue)
    target_compile_definitions(dnmap-viewer PRIVATE DNMAP_VIEWER_WEB_DIR="${DNMAP_VIEWER_WEB_DIR}")
    install(TARGETS dnmap-viewer)
    install(DIRECTORY viewer/web/ DESTINATION ${CMAKE_INSTALL_DATADIR}/dnmap/viewer)
  endif()
else()
  message(STATUS "Boost not found: dnmap-viewer is not built (apt install libboost-dev)")
endif()
