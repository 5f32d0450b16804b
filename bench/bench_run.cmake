# bench_run: `racer-sumo run` at traffic scale (the on-ramp motorway filled with about 1000
# vehicles): steps/s of SUMO alone and of run with every car OVRV-controlled, libsumo, side by side;
# and libtraci with and without subscriptions.
if(TARGET racer_sumo)
  add_executable(bench_run ${CMAKE_CURRENT_LIST_DIR}/bench_run.cpp)
  target_link_libraries(bench_run PRIVATE racer_sumo racer_runtime racer_warnings)
endif()
