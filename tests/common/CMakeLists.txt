racer_add_test(test_common SOURCES test_atomic_file.cpp test_json_fields.cpp test_worker_pool.cpp LIBS racer_common LABELS common)
