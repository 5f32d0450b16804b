# bench_runtime: inference GFLOP/s of every network kind per batched call (SUMO's per-step call),
# against this machine's fp32 FMA peak measured in the same run.
add_executable(bench_runtime ${CMAKE_CURRENT_LIST_DIR}/bench_runtime.cpp)
target_link_libraries(bench_runtime PRIVATE racer_runtime nlohmann_json::nlohmann_json Threads::Threads racer_warnings)
