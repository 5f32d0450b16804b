# Closed-loop rollout, metrics and the shared integrator.
add_library(racer_eval STATIC integrator.cpp closed_loop.cpp)
target_link_libraries(racer_eval PUBLIC racer_data racer_models PRIVATE racer_warnings)
