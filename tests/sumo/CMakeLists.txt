# sumo_cf: the controller's SUMO-free parts, and integration tests that run Debian's SUMO 1.15
# (libsumo in-process and libtraci against a spawned sumo or sumo-gui; the sumo-gui tests start their
# own Xvfb and skip, saying so, where sumo-gui or Xvfb is missing). Each SUMO test takes seconds.
if(TARGET racer_sumo)
  racer_add_test(test_sumo
    SOURCES test_controller.cpp test_sumo_run.cpp test_parity.cpp test_sweep.cpp test_safety.cpp
            test_string_stability.cpp test_platoon_replay.cpp test_traci.cpp test_gui.cpp test_run_rules.cpp
            test_run.cpp test_fleet.cpp test_accounting.cpp test_platoon_start.cpp test_intervention_causes.cpp
    LIBS racer_sumo
    LABELS sumo)
  target_compile_definitions(test_sumo PRIVATE RACER_SUMO_CLI="$<TARGET_FILE:racer-sumo>")
  add_dependencies(test_sumo racer-sumo)
endif()
