# The inference runtime: the learned network's forward pass and its weights file.
racer_add_test(test_runtime
  SOURCES test_net_forward.cpp test_net_file.cpp test_net_monotone.cpp test_net_fp32.cpp test_support_blend.cpp
  LIBS racer_runtime Threads::Threads
  LABELS runtime)
