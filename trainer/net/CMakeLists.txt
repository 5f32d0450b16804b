# The network of models/net_spec.h on the autodiff tape: its forward graph with the tangents of its
# output w.r.t. the physical state (net_graph), the batches it runs on, the per-thread tapes, and
# its predictions and exact input derivatives (net_eval). Below both train/ (the losses) and
# certify/ (which re-checks its counterexamples here), so the verifier never depends on the trainer.
add_library(racer_net STATIC
  net_batch.cpp
  thread_tapes.cpp
  net_graph.cpp
  net_eval.cpp
)
target_link_libraries(racer_net
  PUBLIC racer_autodiff racer_models Eigen3::Eigen
  PRIVATE racer_warnings)
