# net_loss with gradient at the reference's sizes (batch 64, window 10, dense/merge 32), 2x64 and 5x64.
if(TARGET benchmark::benchmark AND TARGET racer_train)
  add_executable(bench_net_loss ${CMAKE_CURRENT_LIST_DIR}/bench_net_loss.cpp)
  target_link_libraries(bench_net_loss PRIVATE racer_train benchmark::benchmark racer_warnings)
endif()
