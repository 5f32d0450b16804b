# bench_sumo: simulation steps per second with N = 10, 100, 1000 followers: SUMO alone (its ACC
# model), OVRV-controlled, window-RACER-controlled and racer-s-controlled (randomly initialised 2x64
# networks), libsumo and libtraci side by side, with the controller's time per vehicle and step.
if(TARGET racer_sumo)
  add_executable(bench_sumo ${CMAKE_CURRENT_LIST_DIR}/bench_sumo.cpp)
  target_link_libraries(bench_sumo PRIVATE racer_sumo racer_runtime nlohmann_json::nlohmann_json racer_warnings)
endif()
