# The RDC certifier (racer-train certify): interval arithmetic, interval bound propagation of the
# network's derivatives, the counterexample search and branch-and-bound over the state box.
add_library(racer_certify STATIC
  interval.cpp
  sym_interval.cpp
  state_box.cpp
  net_bounds.cpp
  physics_head_bounds.cpp
  counterexample_search.cpp
  branch_and_bound.cpp
  fp32_path.cpp
  certify.cpp
)
target_link_libraries(racer_certify
  PUBLIC racer_net racer_runtime racer_models racer_common Eigen3::Eigen nlohmann_json::nlohmann_json
  PRIVATE racer_warnings)
