# Benchmark drivers: bench/<name>_bench.cpp -> bench_<name>, linked against
# the module it measures (so a module's bench builds without the rest).
# The user-facing benchmarks are `mocapdb bench ...`.
set(MOCAPDB_BENCH_LIB_io mocapdb_io)
set(MOCAPDB_BENCH_LIB_distance mocapdb_distance)
set(MOCAPDB_BENCH_LIB_index mocapdb_index)
set(MOCAPDB_BENCH_LIB_embed mocapdb_db)
set(MOCAPDB_BENCH_LIB_skeleton_variants mocapdb_skeleton)
file(GLOB MOCAPDB_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_bench.cpp)
foreach(src ${MOCAPDB_BENCH_SOURCES})
  get_filename_component(stem ${src} NAME_WE)
  string(REGEX REPLACE "_bench$" "" name ${stem})
  set(lib ${MOCAPDB_BENCH_LIB_${name}})
  if(NOT lib)
    set(lib mocapdb_db)
  endif()
  add_executable(bench_${name} ${src})
  target_link_libraries(bench_${name} PRIVATE ${lib} mocapdb_warnings)
endforeach()
