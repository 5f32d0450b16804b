# Autodiff ops, the network's graph (net/) and the NN / PINN / RACER loss (train/net_loss):
# gradients and input derivatives against central differences.
racer_add_test(test_autodiff
  SOURCES test_ops.cpp test_net_loss.cpp
  LIBS racer_train racer_net racer_autodiff
  LABELS autodiff)
