# Benchmark drivers: bench/<name>_bench.cpp -> bench_<name>. The user-facing
# benchmarks are `mocapdb bench ...`; these are module-level drivers.
file(GLOB MOCAPDB_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_bench.cpp)
foreach(src ${MOCAPDB_BENCH_SOURCES})
  get_filename_component(stem ${src} NAME_WE)
  string(REGEX REPLACE "_bench$" "" name ${stem})
  add_executable(bench_${name} ${src})
  target_link_libraries(bench_${name} PRIVATE mocapdb_db mocapdb_warnings)
endforeach()
