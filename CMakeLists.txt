cmake_minimum_required(VERSION 3.20)
project(mocapdb VERSION 0.1.0 LANGUAGES C CXX)

# Build options. All prefixed MOCAPDB_.
option(MOCAPDB_WERROR "Treat warnings as errors (CI turns this on)" OFF)
option(MOCAPDB_SANITIZE "Build with -fsanitize=address,undefined" OFF)
option(MOCAPDB_TSAN "Build with -fsanitize=thread" OFF)
option(MOCAPDB_NATIVE "Compile with -march=native (not portable; off for installs)" OFF)
option(MOCAPDB_BUILD_TESTS "Build the doctest suites" ON)
option(MOCAPDB_BUILD_FUZZ "Build libFuzzer targets (needs clang)" OFF)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  # -O2 rather than -O3: the DTW and kNN kernels are written so that -O2 with
  # tree vectorisation (GCC 12 enables it at -O2) already vectorises them, and
  # -O3's extra unrolling grew code without a measured gain.
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()
set(CMAKE_CXX_FLAGS_RELWITHDEBINFO "-O2 -g -DNDEBUG")

include(GNUInstallDirs)
find_package(PkgConfig REQUIRED)
find_package(Threads REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(FlatBuffers REQUIRED CONFIG)   # libflatbuffers-dev
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 REQUIRED CONFIG)
pkg_check_modules(LMDB REQUIRED IMPORTED_TARGET lmdb)
pkg_check_modules(ZSTD REQUIRED IMPORTED_TARGET libzstd)
find_path(SPECTRA_INCLUDE_DIR Spectra/SymEigsSolver.h REQUIRED)
find_program(FLATC flatc REQUIRED)

add_library(mocapdb_warnings INTERFACE)
target_compile_options(mocapdb_warnings INTERFACE -Wall -Wextra -Wpedantic
  $<$<CXX_COMPILER_ID:GNU>:-Wshadow=local> -Wno-unused-parameter $<$<BOOL:${MOCAPDB_WERROR}>:-Werror>)
if(MOCAPDB_NATIVE)
  add_compile_options(-march=native)
endif()
if(MOCAPDB_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()
if(MOCAPDB_TSAN)
  add_compile_options(-fsanitize=thread)
  add_link_options(-fsanitize=thread)
endif()

# --- generated FlatBuffers headers (never committed) ---
file(GLOB MOCAPDB_SCHEMAS CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/schema/*.fbs)
set(MOCAPDB_GEN_DIR ${CMAKE_BINARY_DIR}/generated)
set(MOCAPDB_GEN_HEADERS)
foreach(fbs ${MOCAPDB_SCHEMAS})
  get_filename_component(stem ${fbs} NAME_WE)
  set(out ${MOCAPDB_GEN_DIR}/schema/${stem}_generated.h)
  add_custom_command(OUTPUT ${out}
    COMMAND ${FLATC} --cpp --scoped-enums -o ${MOCAPDB_GEN_DIR}/schema ${fbs}
    DEPENDS ${fbs} COMMENT "flatc ${stem}.fbs")
  list(APPEND MOCAPDB_GEN_HEADERS ${out})
endforeach()
add_custom_target(mocapdb_schema DEPENDS ${MOCAPDB_GEN_HEADERS})

# --- version header from project(VERSION) ---
configure_file(cmake/version.h.in ${MOCAPDB_GEN_DIR}/mocapdb/version.h @ONLY)

# mocapdb_module(NAME DIR DEPS...): every .cpp in DIR (excluding *_test.cpp)
# becomes an object library; the modules are linked into one libmocapdb.
set(MOCAPDB_MODULE_OBJECTS)
function(mocapdb_module name dir)
  file(GLOB srcs CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/${dir}/*.cpp)
  if(NOT srcs)
    set(srcs ${CMAKE_SOURCE_DIR}/cmake/empty.cpp)
  endif()
  add_library(mocapdb_${name} STATIC ${srcs})
  add_dependencies(mocapdb_${name} mocapdb_schema)
  target_include_directories(mocapdb_${name} PUBLIC
    $<BUILD_INTERFACE:${CMAKE_SOURCE_DIR}>
    $<BUILD_INTERFACE:${CMAKE_SOURCE_DIR}/engine/include>
    $<BUILD_INTERFACE:${MOCAPDB_GEN_DIR}>)
  target_link_libraries(mocapdb_${name} PRIVATE mocapdb_warnings PUBLIC ${ARGN})
endfunction()

mocapdb_module(core     engine/core)
mocapdb_module(storage  storage     mocapdb_core PkgConfig::LMDB PkgConfig::ZSTD flatbuffers::flatbuffers_shared)
mocapdb_module(io       engine/io   mocapdb_core)
mocapdb_module(skeleton engine/skeleton mocapdb_io Eigen3::Eigen nlohmann_json::nlohmann_json)
mocapdb_module(features engine/features mocapdb_skeleton Eigen3::Eigen)
mocapdb_module(embed    engine/embed mocapdb_core Eigen3::Eigen Threads::Threads)
target_include_directories(mocapdb_embed PUBLIC ${SPECTRA_INCLUDE_DIR})
mocapdb_module(distance engine/distance mocapdb_core Threads::Threads)
mocapdb_module(index    engine/index mocapdb_distance)
# The bounds kernel has a generic and an AVX2 build that must round alike
# (a candidate pruned on one CPU must be pruned on every CPU): no FMA
# contraction even under MOCAPDB_NATIVE (GCC contracts in C++ by default).
set_source_files_properties(engine/index/ref_columns.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
# Subsequence search's box bounds must not round above the DP's frame costs.
set_source_files_properties(engine/distance/subsequence.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
# The endpoint table's block bounds equal the per-entry ones (lower_bounds.cpp,
# Cascade::endpoint_bound in cascade.cpp) bit for bit, also under
# MOCAPDB_NATIVE: no FMA contraction in any of the three. Nor in the DP's
# frame costs (dtw.cpp, and ERP/TWED's in metric_distances.cpp): a fused
# t*t+s rounds up to an ulp below the bounds' unfused sum, so an LB_Kim or
# LB_Keogh at the margin would exceed the distance it bounds (an answer of
# the naive scan pruned by the exact one).
set_source_files_properties(engine/distance/endpoint_table.cpp engine/distance/lower_bounds.cpp
                            engine/distance/cascade.cpp engine/distance/dtw.cpp
                            engine/distance/metric_distances.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
mocapdb_module(db       engine/db   mocapdb_storage mocapdb_features mocapdb_embed mocapdb_index nlohmann_json::nlohmann_json)

# The installed library: one shared libmocapdb built from the modules.
add_library(mocapdb SHARED cmake/empty.cpp)
add_library(mocapdb::mocapdb ALIAS mocapdb)
target_link_libraries(mocapdb PRIVATE -Wl,--whole-archive mocapdb_db mocapdb_index mocapdb_distance
  mocapdb_embed mocapdb_features mocapdb_skeleton mocapdb_io mocapdb_storage mocapdb_core -Wl,--no-whole-archive
  PkgConfig::LMDB PkgConfig::ZSTD Threads::Threads)
target_include_directories(mocapdb PUBLIC
  $<BUILD_INTERFACE:${CMAKE_SOURCE_DIR}/engine/include>
  $<BUILD_INTERFACE:${MOCAPDB_GEN_DIR}>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
set_target_properties(mocapdb PROPERTIES VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR})

add_subdirectory(tools)
add_subdirectory(bench)
if(MOCAPDB_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(MOCAPDB_BUILD_FUZZ)
  add_subdirectory(fuzz)
endif()

# --- install and CMake package ---
include(CMakePackageConfigHelpers)
install(TARGETS mocapdb EXPORT mocapdbTargets
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY engine/include/mocapdb DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(FILES ${MOCAPDB_GEN_DIR}/mocapdb/version.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/mocapdb)
install(EXPORT mocapdbTargets NAMESPACE mocapdb:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/mocapdb)
configure_package_config_file(cmake/mocapdbConfig.cmake.in
  ${CMAKE_BINARY_DIR}/mocapdbConfig.cmake INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/mocapdb)
write_basic_package_version_file(${CMAKE_BINARY_DIR}/mocapdbConfigVersion.cmake COMPATIBILITY SameMajorVersion)
install(FILES ${CMAKE_BINARY_DIR}/mocapdbConfig.cmake ${CMAKE_BINARY_DIR}/mocapdbConfigVersion.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/mocapdb)
configure_file(cmake/mocapdb.pc.in ${CMAKE_BINARY_DIR}/mocapdb.pc @ONLY)
install(FILES ${CMAKE_BINARY_DIR}/mocapdb.pc DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)
