# The training machinery: RNG, init, Adam, windows and normalisation, the loop (early stopping,
# determinism, resume), RDC analysis, a whole `train` run on synthetic OVRV data, and the command
# itself under a real SIGINT.
racer_add_test(test_train
  SOURCES test_train_basics.cpp test_windows.cpp test_trainer.cpp test_rdc_analysis.cpp test_train_run.cpp
          test_rollout_loss.cpp test_runs.cpp
  LIBS racer_train
  LABELS train)
# test_cmd_train runs the racer-train executable; a binary of its own, so that test_train builds
# without racer-train (the ThreadSanitizer stage of .ci/run builds only what its tests need).
racer_add_test(test_cmd_train SOURCES test_cmd_train.cpp LIBS racer_train LABELS train)
add_dependencies(test_cmd_train racer-train)
