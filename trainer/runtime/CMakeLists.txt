# Inference only: the model file and the evaluation of loaded models (no autodiff, no training).
#   model_file.cpp  versioned JSON model file and the kind registry
#   net_model.cpp   the learned network's batched forward pass (NN / PINN / RACER)
#   net_json.cpp    the network's spec + weights <-> JSON, and their validation
add_library(racer_runtime STATIC model_file.cpp net_model.cpp net_json.cpp)
target_link_libraries(racer_runtime PUBLIC racer_models Eigen3::Eigen PRIVATE racer_warnings)
