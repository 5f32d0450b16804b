# racer-train's commands as a user runs them (the executable as a subprocess): compare, and the
# plot script on its output; several runs of one car through train, calibrate, evaluate and compare.
racer_add_test(test_cli SOURCES test_compare.cpp test_runs_cli.cpp LIBS racer_data LABELS cli)
add_dependencies(test_cli racer-train)
