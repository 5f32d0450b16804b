# The inference runtime: the learned network's forward pass and its weights file.
racer_add_test(test_runtime
  SOURCES test_net_forward.cpp test_net_file.cpp test_net_monotone.cpp test_net_fp32.cpp test_support_blend.cpp
          test_monotone_tanh.cpp
  LIBS racer_runtime Threads::Threads
  LABELS runtime)
# GCC 12's AVX-512 min/max intrinsics trip -Wuninitialized where Eigen's packet math inlines them
# (GCC bug 105593; see trainer/runtime/CMakeLists.txt): the test runs the kernels' tanh directly.
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
  set_source_files_properties(test_monotone_tanh.cpp PROPERTIES COMPILE_OPTIONS -Wno-uninitialized)
endif()
