# libFuzzer targets: fuzz/<name>_fuzz.cpp -> fuzz_<name>. Configure with
#   CC=clang CXX=clang++ cmake -DMOCAPDB_BUILD_FUZZ=ON -DMOCAPDB_SANITIZE=ON
file(GLOB MOCAPDB_FUZZ_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_fuzz.cpp)
foreach(src ${MOCAPDB_FUZZ_SOURCES})
  get_filename_component(stem ${src} NAME_WE)
  string(REGEX REPLACE "_fuzz$" "" name ${stem})
  add_executable(fuzz_${name} ${src})
  target_compile_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  target_link_libraries(fuzz_${name} PRIVATE mocapdb_db)
endforeach()
