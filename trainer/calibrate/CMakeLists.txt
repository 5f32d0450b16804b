# Ceres problems: one-step acceleration objective and trajectory (closed-loop spacing) objective,
# for every physical model of physical_laws.h.
add_library(racer_calibrate STATIC calibrate.cpp)
target_link_libraries(racer_calibrate PUBLIC racer_data racer_models racer_eval Ceres::ceres PRIVATE racer_warnings)
