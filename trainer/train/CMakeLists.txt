# Training NN / PINN / RACER: the differentiable network and its losses (net_graph, net_loss; on
# racer_autodiff), and the training machinery around them (windows, init, Adam, the loop with
# early stopping and checkpoints, progress, RDC analysis, the whole `train` run).
add_library(racer_train STATIC
  net_graph.cpp
  net_loss.cpp
  rollout_loss.cpp
  rng.cpp
  weight_vector.cpp
  init.cpp
  adam.cpp
  windows.cpp
  trainer.cpp
  checkpoint.cpp
  progress.cpp
  rdc_analysis.cpp
  train_run.cpp
  support_fit.cpp
)
target_link_libraries(racer_train
  PUBLIC racer_autodiff racer_runtime racer_eval racer_data racer_calibrate racer_models Eigen3::Eigen Threads::Threads
  PRIVATE racer_warnings)
