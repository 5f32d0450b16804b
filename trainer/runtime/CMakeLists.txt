# Inference only: the model file and the evaluation of loaded models (no autodiff, no training).
add_library(racer_runtime STATIC model_file.cpp)
target_link_libraries(racer_runtime PUBLIC racer_models Eigen3::Eigen PRIVATE racer_warnings)
