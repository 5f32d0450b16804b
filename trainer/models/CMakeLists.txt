# The car-following model interface and the physical models (OVRV, IDM, Gipps).
add_library(racer_models INTERFACE)
target_link_libraries(racer_models INTERFACE racer_common)
