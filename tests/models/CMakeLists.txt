racer_add_test(test_models SOURCES test_models.cpp test_acc.cpp LIBS racer_models racer_runtime Ceres::ceres LABELS models)
