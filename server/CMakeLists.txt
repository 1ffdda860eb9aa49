# The mapping server: a library of its parts (store, ingest, regions, training) and the daemon.
set(DNMAP_SERVER_CORE store.cpp ingest.cpp shard_peers.cpp region_trainer.cpp region_feeder.cpp sample_prefetch.cpp server_config.cpp latency_log.cpp
                      ros_ingest.cpp)
add_library(dnmap_server STATIC ${DNMAP_SERVER_CORE})
target_include_directories(dnmap_server PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(dnmap_server PUBLIC dnmap_core dnmap_wire_common PRIVATE dnmap_warnings SQLite::SQLite3 PkgConfig::ZSTD
                                   nlohmann_json::nlohmann_json)

# The daemon needs the transport (at least one DDS vendor).
if(TARGET dnmap_wire)
  add_library(dnmap_server_daemon STATIC mapping_server.cpp)
  target_link_libraries(dnmap_server_daemon PUBLIC dnmap_server dnmap_wire PRIVATE dnmap_cli_support dnmap_warnings)
  target_compile_definitions(dnmap_server_daemon PRIVATE DNMAP_MODEL_DIR="${PROJECT_SOURCE_DIR}/deploy/models")
  add_executable(dnmap-server main.cpp)
  target_link_libraries(dnmap-server PRIVATE dnmap_server_daemon dnmap_cli_support dnmap_warnings dnmap_glue)
  install(TARGETS dnmap-server)
endif()
