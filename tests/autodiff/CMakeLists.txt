# Autodiff ops and the NN / PINN / RACER loss: gradients against central differences.
# net_loss.cpp and net_graph.cpp belong to racer_train (trainer/train/CMakeLists.txt, owned by the
# training loop); while that library does not compile them, they are compiled into this test.
set(RACER_NET_LOSS_LIBS racer_autodiff racer_models)
set(RACER_NET_LOSS_SOURCES ${PROJECT_SOURCE_DIR}/trainer/train/net_loss.cpp ${PROJECT_SOURCE_DIR}/trainer/train/net_graph.cpp)
if(TARGET racer_train)
  get_target_property(racer_train_sources racer_train SOURCES)
  if(racer_train_sources MATCHES "net_loss.cpp")
    set(RACER_NET_LOSS_LIBS racer_train racer_autodiff)
    set(RACER_NET_LOSS_SOURCES)
  endif()
endif()
racer_add_test(test_autodiff
  SOURCES test_ops.cpp test_net_loss.cpp ${RACER_NET_LOSS_SOURCES}
  LIBS ${RACER_NET_LOSS_LIBS}
  LABELS autodiff)
