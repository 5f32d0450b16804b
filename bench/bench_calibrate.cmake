# Calibration speed (issue 2): 5.5k rows, accel objective < 0.1 s, trajectory objective < 1 s.
if(TARGET benchmark::benchmark)
  add_executable(bench_calibrate ${CMAKE_CURRENT_LIST_DIR}/bench_calibrate.cpp)
  target_link_libraries(bench_calibrate PRIVATE racer_calibrate racer_data benchmark::benchmark racer_warnings)
  # The real data folder the tests use (a cache variable of tests/CMakeLists.txt), else its default.
  if(NOT DEFINED RACER_SHARED_DATA)
    set(RACER_SHARED_DATA "${PROJECT_SOURCE_DIR}/../shared/data/real")
  endif()
  target_compile_definitions(bench_calibrate PRIVATE RACER_SHARED_DATA="${RACER_SHARED_DATA}")
endif()
