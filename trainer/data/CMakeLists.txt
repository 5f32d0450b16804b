# Trajectory readers, validation, targets and splits, and the synthetic ACC test track.
add_library(racer_data STATIC
  trajectory.cpp
  csv_table.cpp
  readers.cpp
  platoon_chain.cpp
  dataset.cpp
  deterministic.cpp
  synth_lead.cpp
  synth.cpp
  run_groups.cpp
  writers.cpp
)
target_link_libraries(racer_data PUBLIC racer_common PRIVATE racer_warnings)
