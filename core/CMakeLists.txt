# The method: a plain library with no DDS and no global state.
# Sources are globbed so that modules can be added without touching this file.
file(GLOB DNMAP_CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
# Shared, so that PCL, yaml-cpp and zstd stay private to it for programs that link the installed SDK.
add_library(dnmap_core SHARED ${DNMAP_CORE_SOURCES})
set_target_properties(dnmap_core PROPERTIES EXPORT_NAME core VERSION ${PROJECT_VERSION}
                                            SOVERSION ${PROJECT_VERSION_MAJOR}.${PROJECT_VERSION_MINOR})
# errno is never read: without it, sqrt in the optimiser's row loops compiles to vector instructions.
set_source_files_properties(src/trainer.cpp src/optimizer.cpp PROPERTIES COMPILE_OPTIONS -fno-math-errno)
target_include_directories(dnmap_core PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
                                             $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
# No public header includes PCL (only dataset, metrics and mesher sources do).
target_compile_definitions(dnmap_core PRIVATE ${PCL_DEFINITIONS})
target_include_directories(dnmap_core SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
# Eigen is in the public headers; OpenMP only in the sources (a target that uses it links it itself).
target_link_libraries(dnmap_core
  PUBLIC Eigen3::Eigen Threads::Threads
  PRIVATE dnmap_warnings OpenMP::OpenMP_CXX ${PCL_LIBRARIES} yaml-cpp PkgConfig::ZSTD ${CMAKE_DL_LIBS})
install(TARGETS dnmap_core EXPORT dnmapTargets)
install(DIRECTORY include/dnmap DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} FILES_MATCHING PATTERN "*.hpp")

add_subdirectory(sim)

# What every program's command line shares (CLI11, header-only: a private build dependency, never
# installed or exported): exit codes, --version from the project's version, config options, progress.
add_library(dnmap_cli_support STATIC cli/support/cli_app.cpp cli/support/progress.cpp)
target_include_directories(dnmap_cli_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/cli/support/include)
target_compile_definitions(dnmap_cli_support PRIVATE DNMAP_VERSION="${PROJECT_VERSION}")
target_link_libraries(dnmap_cli_support PUBLIC dnmap_core CLI11::CLI11 PRIVATE dnmap_warnings dnmap_glue)

# The dnmap command-line tool: one file per subcommand group, benchmarks beside the code in bench/.
file(GLOB DNMAP_CLI_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cli/*.cpp
     ${CMAKE_CURRENT_SOURCE_DIR}/bench/*.cpp)
add_executable(dnmap ${DNMAP_CLI_SOURCES})
target_include_directories(dnmap PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/cli ${CMAKE_CURRENT_SOURCE_DIR}/bench)
target_link_libraries(dnmap PRIVATE dnmap_core dnmap_sim dnmap_cli_support dnmap_warnings dnmap_glue
                                    nlohmann_json::nlohmann_json OpenMP::OpenMP_CXX)  # the engine bench's threads
# The benchmarks' own loops are timed: they keep the build type's flags.
file(GLOB DNMAP_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench/*.cpp)
set_source_files_properties(${DNMAP_BENCH_SOURCES} TARGET_DIRECTORY dnmap PROPERTIES COMPILE_OPTIONS
                            "$<$<CONFIG:Release>:-O3>")
install(TARGETS dnmap)

