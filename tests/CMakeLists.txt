# One doctest executable per module folder: tests/<module>/*.cpp -> <module>_tests,
# linked against that module (and what it depends on). Registered with CTest.
find_path(DOCTEST_INCLUDE_DIR doctest/doctest.h REQUIRED)
add_library(mocapdb_test_main STATIC test_main.cpp test_support.cpp)
target_include_directories(mocapdb_test_main PUBLIC ${DOCTEST_INCLUDE_DIR} ${CMAKE_CURRENT_SOURCE_DIR}
  ${CMAKE_SOURCE_DIR} ${CMAKE_SOURCE_DIR}/engine/include)
target_compile_definitions(mocapdb_test_main PUBLIC
  MOCAPDB_SOURCE_DIR="${CMAKE_SOURCE_DIR}")

function(mocapdb_test_suite module)
  file(GLOB srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/*.cpp)
  if(NOT srcs)
    return()
  endif()
  add_executable(${module}_tests ${srcs})
  target_link_libraries(${module}_tests PRIVATE mocapdb_test_main mocapdb_warnings ${ARGN})
  add_test(NAME ${module} COMMAND ${module}_tests)
  set_tests_properties(${module} PROPERTIES ENVIRONMENT
    "MOCAPDB_DATA=$ENV{MOCAPDB_DATA}" TIMEOUT 1800)
endfunction()

mocapdb_test_suite(core     mocapdb_core)
mocapdb_test_suite(storage  mocapdb_storage)
mocapdb_test_suite(io       mocapdb_io)
mocapdb_test_suite(skeleton mocapdb_skeleton mocapdb_io)
mocapdb_test_suite(features mocapdb_features mocapdb_skeleton mocapdb_io)
mocapdb_test_suite(embed    mocapdb_embed)
mocapdb_test_suite(distance mocapdb_distance)
mocapdb_test_suite(index    mocapdb_index mocapdb_distance)
mocapdb_test_suite(db       mocapdb_db)
mocapdb_test_suite(tools    mocapdb_db)

# The command line itself (argument checks, exit codes, notes) on the fixtures.
if(TARGET mocapdb_cli)
  add_test(NAME cli COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/cli_test.sh $<TARGET_FILE:mocapdb_cli>
                            ${CMAKE_CURRENT_SOURCE_DIR}/fixtures)
  set_tests_properties(cli PROPERTIES TIMEOUT 600)
endif()
