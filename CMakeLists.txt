cmake_minimum_required(VERSION 3.22)
project(dnmap VERSION 0.1.0 LANGUAGES C CXX)

# Release with portable flags unless the user asks otherwise.
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(DNMAP_BUILD_TESTS "Build the GoogleTest suites" ON)
option(DNMAP_BUILD_BENCHMARKS "Build the benchmark programs beside the code (dnmap_wire_bench)" ON)
option(DNMAP_WITH_FASTDDS "Build the Fast DDS transport backend" ON)
option(DNMAP_WITH_CYCLONEDDS "Build the Cyclone DDS transport backend" ON)
option(DNMAP_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(DNMAP_SANITIZE_THREAD "Build with ThreadSanitizer (not with DNMAP_SANITIZE)" OFF)
option(DNMAP_NATIVE "Optimise for this machine's CPU (-march=native); not portable" OFF)
option(DNMAP_BUILD_FUZZERS "Build libFuzzer harnesses (needs clang)" OFF)

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
# Installed programs and libraries find the dnmap libraries beside them, from any prefix.
file(RELATIVE_PATH DNMAP_BIN_TO_LIB /${CMAKE_INSTALL_BINDIR} /${CMAKE_INSTALL_LIBDIR})
set(CMAKE_INSTALL_RPATH "$ORIGIN/${DNMAP_BIN_TO_LIB};$ORIGIN")
include(DnmapWarnings)
include(DnmapGlue)
include(DnmapIdl)

if(DNMAP_NATIVE)
  add_compile_options(-march=native)
endif()
if(DNMAP_SANITIZE AND DNMAP_SANITIZE_THREAD)
  message(FATAL_ERROR "DNMAP_SANITIZE and DNMAP_SANITIZE_THREAD exclude each other: one tree each")
endif()
# The sanitizer trees (CI's, RelWithDebInfo) keep line tables only (-g1): a report's stack still names
# file and line, and full debug information was a third of their compile time (docs/benchmarks.md).
if((DNMAP_SANITIZE OR DNMAP_SANITIZE_THREAD OR DNMAP_BUILD_FUZZERS) AND CMAKE_BUILD_TYPE STREQUAL "RelWithDebInfo")
  foreach(lang C CXX)
    string(REGEX REPLACE "(^| )-g( |$)" "\\1-g1\\2" CMAKE_${lang}_FLAGS_RELWITHDEBINFO "${CMAKE_${lang}_FLAGS_RELWITHDEBINFO}")
  endforeach()
endif()
if(DNMAP_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()
if(DNMAP_SANITIZE_THREAD)
  add_compile_options(-fsanitize=thread -fno-omit-frame-pointer)
  add_link_options(-fsanitize=thread)
endif()

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(OpenMP REQUIRED COMPONENTS CXX)
find_package(Threads REQUIRED)
find_package(PCL 1.10 REQUIRED COMPONENTS common io kdtree search)
find_package(yaml-cpp REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(ZSTD REQUIRED IMPORTED_TARGET libzstd)
find_package(SQLite3 REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(CLI11 2.1 REQUIRED)  # command lines of the programs (header-only, private)

if(NOT DNMAP_WITH_FASTDDS AND NOT DNMAP_WITH_CYCLONEDDS)
  message(STATUS "dnmap: no DDS vendor enabled: only core/ and its tools are built")
endif()
if(DNMAP_WITH_FASTDDS)
  find_package(fastcdr REQUIRED)
  find_package(fastrtps REQUIRED)
  find_program(FASTDDSGEN fastddsgen REQUIRED)
endif()
if(DNMAP_WITH_CYCLONEDDS)
  find_package(CycloneDDS REQUIRED)
  find_program(IDLC idlc REQUIRED)
endif()

if(DNMAP_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
endif()

# Where the loopback DDS profiles live, for tests and tools started from the build tree.
set(DNMAP_DDS_PROFILE_DIR ${CMAKE_CURRENT_SOURCE_DIR}/deploy/dds)

add_subdirectory(core)
add_subdirectory(idl)  # without a DDS vendor: only the wire's plain types
add_subdirectory(server)
add_subdirectory(client)

# cmake --install: programs, libraries and headers (above), the shipped data under share/dnmap, and the
# package a robot's own CMake project finds with find_package(dnmap): dnmap::core, dnmap::transport and
# dnmap::client (PCL, yaml-cpp, zstd and the DDS vendors stay private to the shared libraries).
install(DIRECTORY deploy/dds/ DESTINATION ${CMAKE_INSTALL_DATADIR}/dnmap/dds FILES_MATCHING PATTERN "*.xml")
install(DIRECTORY deploy/models/ DESTINATION ${CMAKE_INSTALL_DATADIR}/dnmap/models)
install(DIRECTORY deploy/config/ DESTINATION ${CMAKE_INSTALL_DATADIR}/dnmap/config)
install(DIRECTORY deploy/shards/ DESTINATION ${CMAKE_INSTALL_DATADIR}/dnmap/shards)  # a two-host example (docs/scaling.md)
set(DNMAP_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/dnmap)
install(EXPORT dnmapTargets NAMESPACE dnmap:: DESTINATION ${DNMAP_CMAKE_DIR})
set(DNMAP_HAS_TRANSPORT OFF)
if(TARGET dnmap_wire)
  set(DNMAP_HAS_TRANSPORT ON)
endif()
configure_package_config_file(cmake/dnmapConfig.cmake.in ${PROJECT_BINARY_DIR}/dnmapConfig.cmake
                              INSTALL_DESTINATION ${DNMAP_CMAKE_DIR} PATH_VARS CMAKE_INSTALL_DATADIR)
write_basic_package_version_file(${PROJECT_BINARY_DIR}/dnmapConfigVersion.cmake
                                 COMPATIBILITY SameMinorVersion)
install(FILES ${PROJECT_BINARY_DIR}/dnmapConfig.cmake ${PROJECT_BINARY_DIR}/dnmapConfigVersion.cmake
        DESTINATION ${DNMAP_CMAKE_DIR})

if(DNMAP_BUILD_TESTS)
  add_subdirectory(tests)
endif()
if(DNMAP_BUILD_FUZZERS)
  add_subdirectory(tests/fuzz)
endif()
