# Inference only: the model file and the evaluation of loaded models (no autodiff, no training).
#   model_file.cpp  versioned JSON model file and the kind registry
#   net_model.cpp   the learned network's batched forward pass (fp32 and the double reference)
#   net_kernels.cpp the fp32 micro-kernels it runs on (packed weights, fused LSTM cell)
#   net_json.cpp    the network's spec + weights <-> JSON, and their validation
#   support_blend.cpp  the training support and the blend of a learned model with its car's ACC law
add_library(racer_runtime STATIC model_file.cpp net_model.cpp net_kernels.cpp net_json.cpp support_blend.cpp)
target_link_libraries(racer_runtime PUBLIC racer_models racer_eval Eigen3::Eigen PRIVATE racer_warnings)
# GCC 12's AVX-512 min/max intrinsics initialise a register from itself (`__Y = __Y`, GCC bug
# 105593, fixed in 13), which -Wuninitialized reports wherever Eigen's packet math inlines them.
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
  set_source_files_properties(net_kernels.cpp PROPERTIES COMPILE_OPTIONS -Wno-uninitialized)
endif()
