# racer-train's and racer-sumo's commands as a user runs them (the executables as subprocesses):
# compare and the plot script on its output, several runs of one car through train, calibrate,
# evaluate and compare, and the exit status and message of bad input.
racer_add_test(test_cli SOURCES test_compare.cpp test_runs_cli.cpp test_bad_input.cpp test_catalog.cpp LIBS racer_data racer_runtime
               LABELS cli)
add_dependencies(test_cli racer-train)
if(TARGET racer-sumo)
  add_dependencies(test_cli racer-sumo)
endif()
