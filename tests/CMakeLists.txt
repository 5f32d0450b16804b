# GoogleTest via CTest. One test executable per pipeline stage, in the folder of the stage's name
# (train has a second, test_cmd_train, for the tests that run the racer-train executable).
include(GoogleTest)
# Real ACC data lives beside the project and must never be copied into it; tests that use it skip
# (saying so) where it is absent.
set(RACER_SHARED_DATA "${PROJECT_SOURCE_DIR}/../shared/data/real" CACHE PATH "Real ACC data folder")

function(racer_add_test name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS;LABELS" ${ARGN})
  # Every test has a stage label, so `ctest -L STAGE` (and the label list in docs/guide.md, which
  # scripts/check_docs.sh compares with `ctest --print-labels`) covers every test.
  if(NOT ARG_LABELS)
    message(FATAL_ERROR "racer_add_test(${name}): LABELS is required (the stage the test belongs to)")
  endif()
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} GTest::gtest GTest::gtest_main racer_warnings)
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/tests)
  target_compile_definitions(${name} PRIVATE
    RACER_SHARED_DATA="${RACER_SHARED_DATA}"
    RACER_TEST_FIXTURES="${PROJECT_SOURCE_DIR}/tests/fixtures"
    RACER_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    RACER_BINARY_DIR="${PROJECT_BINARY_DIR}")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES LABELS "${ARG_LABELS}")
endfunction()

foreach(stage common data synth models autodiff calibrate eval runtime train certify cli pipeline sumo)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${stage}/CMakeLists.txt)
    add_subdirectory(${stage})
  endif()
endforeach()
