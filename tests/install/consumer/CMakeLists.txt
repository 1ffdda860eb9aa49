# A robot's own project: links the installed SDK through find_package(dnmap) and nothing else of DNMap.
cmake_minimum_required(VERSION 3.22)
project(dnmap_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(dnmap 0.1 REQUIRED)
if(NOT dnmap_HAS_TRANSPORT)
  message(FATAL_ERROR "the installed dnmap was built without a DDS vendor")
endif()
add_executable(dnmap_consumer main.cpp)
target_link_libraries(dnmap_consumer PRIVATE dnmap::client)
target_compile_definitions(dnmap_consumer PRIVATE DNMAP_DATA_DIR="${dnmap_DATA_DIR}")
