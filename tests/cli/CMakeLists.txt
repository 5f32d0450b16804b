# racer-train's commands as a user runs them (the executable as a subprocess): compare, and the
# plot script on its output.
racer_add_test(test_cli SOURCES test_compare.cpp LIBS racer_data LABELS cli)
add_dependencies(test_cli racer-train)
