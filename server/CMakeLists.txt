# The mapping server: a library of its parts (store, ingest, regions, scheduler) and the daemon.
file(GLOB DNMAP_SERVER_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER DNMAP_SERVER_SOURCES EXCLUDE REGEX ".*/main\\.cpp$")
add_library(dnmap_server STATIC ${DNMAP_SERVER_SOURCES})
target_include_directories(dnmap_server PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(dnmap_server PUBLIC dnmap_core PRIVATE dnmap_warnings SQLite::SQLite3 PkgConfig::ZSTD)
