# bench_runtime: inference time of the learned network per batched call (SUMO's per-step call).
if(TARGET benchmark::benchmark)
  add_executable(bench_runtime ${CMAKE_CURRENT_LIST_DIR}/bench_runtime.cpp)
  target_link_libraries(bench_runtime PRIVATE racer_runtime benchmark::benchmark racer_warnings)
else()
  message(STATUS "bench_runtime: Google Benchmark not found (libbenchmark-dev), not built")
endif()
