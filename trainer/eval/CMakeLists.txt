# Closed-loop rollout (rollout.h, shared with the trajectory calibration), the evaluator and its
# metrics, and the shared integrator.
add_library(racer_eval STATIC integrator.cpp closed_loop.cpp)
target_link_libraries(racer_eval PUBLIC racer_data racer_models PRIVATE racer_warnings)
