# The client SDK: follow tiles, query SDFs locally, publish submaps; and the dnmap-client tool.
file(GLOB DNMAP_CLIENT_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER DNMAP_CLIENT_SOURCES EXCLUDE REGEX ".*/main\\.cpp$")
add_library(dnmap_client STATIC ${DNMAP_CLIENT_SOURCES})
target_include_directories(dnmap_client PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(dnmap_client PUBLIC dnmap_core PRIVATE dnmap_warnings)
