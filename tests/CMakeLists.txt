# One GoogleTest executable per module folder; files are globbed so suites can be added freely.
# Labels: `unit` (fast, run under sanitizers in CI), `dds` (DDS over loopback profiles),
# `integration` (multi-process, real data), `quality` (trains maps against analytic ground truth).
set(DNMAP_TEST_ENV
  "FASTRTPS_DEFAULT_PROFILES_FILE=${DNMAP_DDS_PROFILE_DIR}/fastdds-loopback.xml"
  "CYCLONEDDS_URI=file://${DNMAP_DDS_PROFILE_DIR}/cyclonedds-loopback.xml"
  "OMP_NUM_THREADS=2"
  # ctest runs two jobs on two cores: OpenMP threads that spin at barriers while the other job holds the
  # core slowed the whole suite by a third (497 s against 381 s on an idle 2-core machine).
  "OMP_WAIT_POLICY=PASSIVE")

# dnmap_test_suite(name dir label [extra sources...] [COST seconds] [STANDALONE files...]): COST is the
# scheduling estimate of each of its tests (ctest starts the costliest first; a fresh tree has no timings
# of its own). The suite is a unity build (DNMAP_UNITY_TESTS): its files compile eight to a translation
# unit, so a test file's helpers in its anonymous namespace must not share a name with another file's of
# the same suite; the STANDALONE files (of `dir`) do, and compile alone.
option(DNMAP_UNITY_TESTS "Compile the test suites as unity builds (their cold build in about 0.8 of the time)" ON)
function(dnmap_test_suite name dir label)
  cmake_parse_arguments(PARSE_ARGV 3 arg "" "COST" "STANDALONE")
  file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/*_test.cpp)
  if(NOT sources)
    return()
  endif()
  set(cost)
  if(arg_COST)
    set(cost COST ${arg_COST})
  endif()
  add_executable(${name} ${sources} ${arg_UNPARSED_ARGUMENTS})
  # Build time: the suites are a third of a fresh build. Their own code is assertions and oracles, so
  # -O1 (dnmap_glue), and GoogleTest and Eigen parsed once a suite.
  target_link_libraries(${name} PRIVATE GTest::gtest GTest::gtest_main dnmap_warnings dnmap_glue)
  target_precompile_headers(${name} PRIVATE <gtest/gtest.h> <Eigen/Dense> <algorithm> <chrono> <filesystem>
                            <functional> <map> <memory> <string> <thread> <vector>)
  if(DNMAP_UNITY_TESTS)
    set_target_properties(${name} PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE 8)
    list(TRANSFORM arg_STANDALONE PREPEND ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/)
    if(arg_STANDALONE)
      set_source_files_properties(${arg_STANDALONE} TARGET_DIRECTORY ${name} PROPERTIES SKIP_UNITY_BUILD_INCLUSION ON)
    endif()
  endif()
  target_compile_definitions(${name} PRIVATE
    DNMAP_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    DNMAP_BINARY_DIR="${PROJECT_BINARY_DIR}"
    DNMAP_DDS_PROFILE_DIR="${DNMAP_DDS_PROFILE_DIR}")
  gtest_discover_tests(${name}
    PROPERTIES LABELS ${label} ENVIRONMENT "${DNMAP_TEST_ENV}" ${cost}
    DISCOVERY_TIMEOUT 60)
  set(${name}_TARGET ${name} PARENT_SCOPE)
endfunction()

# The quality benchmark and its SVG plotter (core/bench/) are compiled in as well: its test runs it on a tiny scene and parses
# its JSON with yaml-cpp (JSON is a subset of YAML's flow style).
dnmap_test_suite(dnmap_core_tests core unit ${PROJECT_SOURCE_DIR}/core/bench/quality_bench.cpp
                 ${PROJECT_SOURCE_DIR}/core/bench/svg_plot.cpp STANDALONE mesher_test.cpp svg_plot_test.cpp)
if(TARGET dnmap_core_tests)
  target_link_libraries(dnmap_core_tests PRIVATE dnmap_core dnmap_sim dnmap_wire_common OpenMP::OpenMP_CXX yaml-cpp nlohmann_json::nlohmann_json PkgConfig::ZSTD)  # hostile inputs are made with zstd
  target_include_directories(dnmap_core_tests PRIVATE ${PROJECT_SOURCE_DIR}/core/bench ${PROJECT_SOURCE_DIR}/core/cli)
endif()

if(TARGET dnmap_wire)
  # The reader process of the cross-process wire tests.
  add_executable(dnmap_wire_peer wire/peer/wire_peer.cpp)
  target_link_libraries(dnmap_wire_peer PRIVATE dnmap_wire dnmap_core dnmap_warnings dnmap_glue CLI11::CLI11)
  dnmap_test_suite(dnmap_wire_tests wire dds)
  if(TARGET dnmap_wire_tests)
    target_link_libraries(dnmap_wire_tests PRIVATE dnmap_wire dnmap_dds_cli dnmap_client dnmap_core)
    target_compile_definitions(dnmap_wire_tests PRIVATE DNMAP_WIRE_PEER="$<TARGET_FILE:dnmap_wire_peer>")
    add_dependencies(dnmap_wire_tests dnmap_wire_peer)
  endif()
endif()

# The participants of the security tests (tests/security), each run as its own process.
if(TARGET dnmap_wire)
  add_executable(dnmap_secure_peer security/peer/secure_peer.cpp)
  target_link_libraries(dnmap_secure_peer PRIVATE dnmap_wire dnmap_core dnmap_warnings dnmap_glue CLI11::CLI11)
  target_compile_definitions(dnmap_secure_peer PRIVATE DNMAP_DDS_PROFILE_DIR="${DNMAP_DDS_PROFILE_DIR}")
  # DDS-Security with real processes (label security): a PKI made by deploy/security/dnmap-pki.sh at test time,
  # a secured dnmap-server, peers playing the fleet and its attackers. About 15 s per vendor pairing.
  if(TARGET dnmap-server AND TARGET dnmap-client)
    dnmap_test_suite(dnmap_security_tests security security COST 8)
    if(TARGET dnmap_security_tests)
      target_link_libraries(dnmap_security_tests PRIVATE dnmap_server dnmap_core)  # reads the server's store
      add_dependencies(dnmap_security_tests dnmap-server dnmap-client dnmap_secure_peer)
    endif()
  endif()
endif()

dnmap_test_suite(dnmap_server_tests server unit STANDALONE ingest_quota_test.cpp shard_peers_test.cpp)
if(TARGET dnmap_server_tests)
  # SQLite: the power-cut test runs the store on a VFS of its own (server/power_cut_vfs.hpp).
  target_link_libraries(dnmap_server_tests PRIVATE dnmap_server dnmap_core SQLite::SQLite3)
endif()

dnmap_test_suite(dnmap_client_tests client unit STANDALONE tile_assembler_test.cpp tile_limits_test.cpp)
if(TARGET dnmap_client_tests)
  # The border test trains tiles as the server does (dnmap_server has no DDS) on a generated street.
  target_link_libraries(dnmap_client_tests PRIVATE dnmap_client dnmap_server dnmap_core)
  if(NOT TARGET dnmap_wire)  # ClientConfig holds the DDS keys: the client library has it with a vendor only
    set_source_files_properties(client/client_config_test.cpp TARGET_DIRECTORY dnmap_client_tests
                                PROPERTIES HEADER_FILE_ONLY ON)
  endif()
  target_include_directories(dnmap_client_tests PRIVATE ${PROJECT_SOURCE_DIR}/core/bench)
endif()

# Map fidelity against analytic planes (trains maps and tiles: a minute or two, so not under the sanitizers).
dnmap_test_suite(dnmap_fidelity_tests fidelity quality COST 40)
if(TARGET dnmap_fidelity_tests)
  target_link_libraries(dnmap_fidelity_tests PRIVATE dnmap_client dnmap_server dnmap_core dnmap_sim)
endif()

if(DNMAP_WITH_FASTDDS OR DNMAP_WITH_CYCLONEDDS)
  add_subdirectory(wire/smoke)
endif()

# Multi-process tests of the server and client (real dnmap-server processes over loopback DDS).
if(TARGET dnmap-server AND TARGET dnmap-client)
  dnmap_test_suite(dnmap_integration_tests integration integration COST 10 STANDALONE hostile_process_test.cpp
                   lossy_link_test.cpp shard_test.cpp trainer_eviction_test.cpp)
  if(TARGET dnmap_integration_tests)
    # SQLite: a test poisons the server's store with a trigger.
    target_link_libraries(dnmap_integration_tests PRIVATE dnmap_client dnmap_server dnmap_core SQLite::SQLite3
                                                          PkgConfig::ZSTD)
    add_dependencies(dnmap_integration_tests dnmap-server dnmap)
  endif()
  # The README's demo, shorter: 3 robots x 5 scans, a smaller training budget, 1M evaluation samples;
  # thresholds from measured short runs (docs/benchmarks.md). Domains 210-230 are outside the range the
  # other integration tests draw from (20-199), so parallel ctest jobs never share a DDS domain. The plain
  # variant (one server, no security) is viewer_browser below, which also checks the demo's verdict.
  # With two shards (DEMO_SHARDS=2, docs/scaling.md): shard-0 on Fast DDS, shard-1 on Cyclone DDS.
  add_test(NAME demo_short_shards COMMAND bash ${PROJECT_SOURCE_DIR}/deploy/demo.sh)
  set_tests_properties(demo_short_shards PROPERTIES COST 35 LABELS integration TIMEOUT 900 RESOURCE_LOCK dnmap_demo ENVIRONMENT
    "DEMO_SHARDS=2;DEMO_SKIP_SETUP=1;DEMO_VIEWER=0;BUILD_DIR=${PROJECT_BINARY_DIR};DEMO_OUT=${PROJECT_BINARY_DIR}/demo_short_shards;DEMO_SCANS=5;DEMO_DOMAIN=212;DEMO_SERVER_CONFIG=${PROJECT_SOURCE_DIR}/deploy/config/demo-short-server.yaml;DEMO_QUERY_POINTS=500000;DEMO_EVAL_SAMPLES=1000000;DEMO_MIN_FSCORE=0.68;DEMO_MAX_CHAMFER_M=0.12;DEMO_MIN_PRECISION=0.72")
  # The same with DEMO_SECURE=1: a PKI in the out dir, every participant secured (all on Fast DDS); about 40 s.
  add_test(NAME demo_short_secure COMMAND bash ${PROJECT_SOURCE_DIR}/deploy/demo.sh)
  set_tests_properties(demo_short_secure PROPERTIES COST 36 LABELS security TIMEOUT 900 RESOURCE_LOCK dnmap_demo ENVIRONMENT
    "DEMO_SECURE=1;DEMO_SKIP_SETUP=1;DEMO_VIEWER=0;BUILD_DIR=${PROJECT_BINARY_DIR};DEMO_OUT=${PROJECT_BINARY_DIR}/demo_short_secure;DEMO_SCANS=5;DEMO_DOMAIN=230;DEMO_SERVER_CONFIG=${PROJECT_SOURCE_DIR}/deploy/config/demo-short-server.yaml;DEMO_QUERY_POINTS=500000;DEMO_EVAL_SAMPLES=1000000;DEMO_MIN_FSCORE=0.68;DEMO_MAX_CHAMFER_M=0.12;DEMO_MIN_PRECISION=0.72")
endif()

# dnmap-viewer: its WebSocket stream over loopback TCP (no DDS), and the page in headless Chromium on the
# short demo (label browser; needs Debian's chromium, python3-websocket and python3-pil).
if(TARGET dnmap_viewer)
  dnmap_test_suite(dnmap_viewer_tests viewer unit)
  if(TARGET dnmap_viewer_tests)
    target_link_libraries(dnmap_viewer_tests PRIVATE dnmap_viewer dnmap_client dnmap_core Boost::boost)  # its WebSocket peer
  endif()
endif()
if(TARGET dnmap-viewer AND TARGET dnmap-server)
  add_test(NAME viewer_browser COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/viewer/browser_test.py)
  # The short demo with the viewer, and the suite's plain short demo: the demo's verdict at the same
  # thresholds as demo_short_secure and demo_short_shards (it was a test of its own, demo_short, until the
  # two ran the same demo twice). Not beside the others (RESOURCE_LOCK): two training servers at once
  # would slow both.
  set_tests_properties(viewer_browser PROPERTIES COST 60 LABELS "browser;integration" TIMEOUT 600 RESOURCE_LOCK dnmap_demo ENVIRONMENT
    "BUILD_DIR=${PROJECT_BINARY_DIR};DEMO_OUT=${PROJECT_BINARY_DIR}/viewer_browser;DEMO_DOMAIN=211;DEMO_SERVER_CONFIG=${PROJECT_SOURCE_DIR}/deploy/config/demo-short-server.yaml;DEMO_HOLD=1;DEMO_QUERY_POINTS=500000;DEMO_EVAL_SAMPLES=1000000;DEMO_MIN_FSCORE=0.68;DEMO_MAX_CHAMFER_M=0.12;DEMO_MIN_PRECISION=0.72")
endif()

# The installed SDK: cmake --install into a temporary prefix, an out-of-tree project built against it with
# find_package(dnmap), run against the installed dnmap-server (domain 212, outside the other tests' ranges).
if(TARGET dnmap-server AND TARGET dnmap-client)
  add_test(NAME install_find_package COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/install/install_test.sh)
  set_tests_properties(install_find_package PROPERTIES COST 15 LABELS integration TIMEOUT 300 ENVIRONMENT
    "BUILD_DIR=${PROJECT_BINARY_DIR};SOURCE_DIR=${PROJECT_SOURCE_DIR};DOMAIN=212")
endif()

# JSON on stdout alone (robot ids with quotes, backslashes, control characters, non-ASCII; Fast DDS's
# own XML errors kept off stdout), parsed back by Python's json. Domain 213.
if(TARGET dnmap-client)
  add_test(NAME json_stdout COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/json/stdout_json_test.py)
  set_tests_properties(json_stdout PROPERTIES COST 19 LABELS integration TIMEOUT 300 ENVIRONMENT
    "BUILD_DIR=${PROJECT_BINARY_DIR};SOURCE_DIR=${PROJECT_SOURCE_DIR};DOMAIN=213")
endif()

# The benchmark plots are shown in the docs (every docs/results/**/*.svg embedded, every image present).
add_test(NAME docs_plots COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/docs/plots_test.py ${PROJECT_SOURCE_DIR})
set_tests_properties(docs_plots PROPERTIES LABELS unit TIMEOUT 30)

# DDS set-up by convention with real processes: ROS_DOMAIN_ID, CYCLONEDDS_URI and
# FASTRTPS_DEFAULT_PROFILES_FILE (all naming loopback profiles) against --domain. Domains 215 and 216.
if(TARGET dnmap-server AND TARGET dnmap-client)
  add_test(NAME dds_convention COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/dds/convention_test.py)
  set_tests_properties(dds_convention PROPERTIES LABELS integration TIMEOUT 120 ENVIRONMENT
    "BUILD_DIR=${PROJECT_BINARY_DIR};SOURCE_DIR=${PROJECT_SOURCE_DIR}")
endif()
# The shipped LAN profiles between two network namespaces of the test's own (root; skipped without). Domain 217.
if(TARGET dnmap-server AND TARGET dnmap-client)
  add_test(NAME dds_lan_netns COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/dds/lan_netns_test.sh)
  set_tests_properties(dds_lan_netns PROPERTIES LABELS integration TIMEOUT 120 SKIP_RETURN_CODE 77 ENVIRONMENT
    "BUILD_DIR=${PROJECT_BINARY_DIR}")
endif()

# Durable writes: every rename of a temporary file follows an fsync of its data and precedes an fsync of
# its folder (strace on the .dnm and shared model writes of the core tests; skipped without strace).
if(TARGET dnmap_core_tests)
  add_test(NAME fsync_rename COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/durability/fsync_rename_test.py)
  set_tests_properties(fsync_rename PROPERTIES LABELS unit TIMEOUT 60 SKIP_RETURN_CODE 77 ENVIRONMENT
    "BUILD_DIR=${PROJECT_BINARY_DIR}")
endif()

# The command lines (CLI11): help at every level, --version from project(), exit 2 with the option named on
# bad input, repeated --set in order, progress on stderr with stdout clean. No DDS participant; about 5 s.
if(TARGET dnmap-server AND TARGET dnmap-client AND TARGET dnmap-viewer)
  add_test(NAME cli COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/cli/cli_test.py)
  set_tests_properties(cli PROPERTIES COST 10 LABELS unit TIMEOUT 120 ENVIRONMENT
    "BUILD_DIR=${PROJECT_BINARY_DIR};SOURCE_DIR=${PROJECT_SOURCE_DIR};OMP_NUM_THREADS=2")
endif()

# The soak benchmark, short (server/bench/soak.sh, issue 16): 8 robots x 10 Hz of 64-beam scans for 40 s
# against one server, a 0.5 GB store quota so that retention and refusal both run; fails when a submap is
# lost or unanswered. About 60-75 s; domain 218. Not beside the demos (RESOURCE_LOCK): both load both cores.
if(TARGET dnmap-server AND TARGET dnmap-client)
  add_test(NAME soak_short COMMAND bash ${PROJECT_SOURCE_DIR}/server/bench/soak.sh ${PROJECT_BINARY_DIR})
  set_tests_properties(soak_short PROPERTIES COST 60 LABELS soak TIMEOUT 300 RESOURCE_LOCK dnmap_demo ENVIRONMENT
    "DURATION=40;WARMUP=15;SCANS=10;SAMPLE_S=2;QUOTA_GB=0.5;ANSWER_TIMEOUT=30;CATCH_UP=5;DOMAIN=218;OUT=${PROJECT_BINARY_DIR}/soak_short")
endif()

# docs/configuration.md is what the programs print (deploy/gen-configuration.sh); under a second.
if(TARGET dnmap-server AND TARGET dnmap-client AND TARGET dnmap-viewer)
  add_test(NAME configuration_doc COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/docs/configuration_doc_test.sh
                                          ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})
  set_tests_properties(configuration_doc PROPERTIES LABELS unit TIMEOUT 60)
endif()

# Every test above that is not a GoogleTest suite runs with the suites' environment too. (The long ones
# carry a COST, seconds on an idle 2-core machine, so that a fresh tree starts them first instead of
# ending on the four that share the dnmap_demo lock one after the other.)
get_property(dnmap_script_tests DIRECTORY PROPERTY TESTS)
foreach(t IN LISTS dnmap_script_tests)
  set_property(TEST ${t} APPEND PROPERTY ENVIRONMENT "OMP_WAIT_POLICY=PASSIVE")
endforeach()
