# A separate project that consumes an installed mocapdb through its CMake
# package: proves the exported targets and public headers are complete.
cmake_minimum_required(VERSION 3.20)
project(mocapdb_consumer CXX)
set(CMAKE_CXX_STANDARD 20)
find_package(mocapdb CONFIG REQUIRED)
add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE mocapdb::mocapdb)
