# The racer-train executable as a user runs it: the foundation pipeline synth -> calibrate ->
# evaluate through real processes, exit codes, JSON outputs and the never-overwrite rule.
racer_add_test(test_pipeline
  SOURCES test_cli_pipeline.cpp
  LIBS racer_common nlohmann_json::nlohmann_json
  LABELS cli)
add_dependencies(test_pipeline racer-train)
