# bench_sumo: simulation steps per second with N = 10, 100, 1000 followers: SUMO alone (its ACC
# model), OVRV-controlled and RACER-controlled (a randomly initialised 2x64 network), libsumo and
# libtraci side by side.
if(TARGET racer_sumo)
  add_executable(bench_sumo ${CMAKE_CURRENT_LIST_DIR}/bench_sumo.cpp)
  target_link_libraries(bench_sumo PRIVATE racer_sumo racer_runtime racer_warnings)
endif()
