include(GoogleTest)
set(LGTSIM_SHARED_DATA "${PROJECT_SOURCE_DIR}/../shared/data" CACHE PATH "shared test data folder")

function(lgtsim_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE ${LGTSIM_TEST_LIBS} GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE LGTSIM_SHARED_DATA="${LGTSIM_SHARED_DATA}"
                                             LGTSIM_BINARY="$<TARGET_FILE:lgtsim>")
  add_dependencies(${name} lgtsim)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60)
endfunction()

set(LGTSIM_TEST_LIBS lgtsim_lgt)
lgtsim_test(core_test core_test.cpp)
lgtsim_test(lgt_test lgt_test.cpp)
lgtsim_test(cli_test cli_test.cpp)
lgtsim_test(validate_test validate_test.cpp)
target_link_libraries(validate_test PRIVATE lgtsim_validate)
target_compile_definitions(validate_test PRIVATE LGTSIM_TESTS_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
