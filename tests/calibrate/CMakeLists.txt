racer_add_test(test_calibrate SOURCES test_calibrate.cpp LIBS racer_calibrate racer_eval racer_data racer_models
  LABELS calibrate)
