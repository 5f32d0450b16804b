racer_add_test(test_synth SOURCES test_synth.cpp LIBS racer_data LABELS synth)
