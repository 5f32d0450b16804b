# Training NN / PINN / RACER: the losses on the network's graph (net_loss; on racer_net), and the
# training machinery around them (windows, init, Adam, the loop with early stopping and checkpoints, progress, RDC analysis, the whole `train` run).
add_library(racer_train STATIC
  net_loss.cpp
  rollout_loss.cpp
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
  PUBLIC racer_net racer_autodiff racer_runtime racer_eval racer_data racer_calibrate racer_models Eigen3::Eigen Threads::Threads
  PRIVATE racer_warnings)
