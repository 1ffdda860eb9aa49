# The LiDAR simulator: procedural city, ray casting (BVH), the spinning sensor, trajectories, the KITTI
# writer and the observed ground truth. `dnmap sim`, the quality benchmarks and the tests use it; the
# method (dnmap_core) does not. Sources are globbed like core's.
file(GLOB DNMAP_SIM_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(dnmap_sim STATIC ${DNMAP_SIM_SOURCES})
set_target_properties(dnmap_sim PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_include_directories(dnmap_sim PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(dnmap_sim PUBLIC dnmap_core PRIVATE dnmap_warnings OpenMP::OpenMP_CXX)
