# The RDC certifier: interval ops, the soundness of the propagated bounds against the exact
# autodiff, proofs and refutations, and the racer-train certify command as a subprocess.
racer_add_test(test_certify
  SOURCES test_interval.cpp test_net_bounds.cpp test_certify.cpp test_cmd_certify.cpp test_physics_head_bounds.cpp
          test_fp32_path.cpp
  LIBS racer_certify
  LABELS certify)
add_dependencies(test_certify racer-train)
