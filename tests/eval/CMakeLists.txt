racer_add_test(test_eval SOURCES test_closed_loop.cpp test_set_speed.cpp LIBS racer_eval racer_data racer_models LABELS eval)
