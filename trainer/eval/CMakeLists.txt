# Closed-loop rollout (rollout.h, shared with the trajectory calibration), the evaluator and its
# metrics, the shared integrator, and the training-envelope policy (envelope.h, shared with sumo_cf).
add_library(racer_eval STATIC integrator.cpp closed_loop.cpp envelope.cpp set_speed.cpp)
target_link_libraries(racer_eval PUBLIC racer_data racer_models PRIVATE racer_warnings)
