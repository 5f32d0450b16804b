# Readers, validation, targets and splits. test_real_data skips itself where ../shared/data/real is absent.
racer_add_test(test_data
  SOURCES test_readers.cpp test_dataset.cpp test_real_data.cpp test_platoon_chain.cpp test_run_groups.cpp
  LIBS racer_data
  LABELS data)
