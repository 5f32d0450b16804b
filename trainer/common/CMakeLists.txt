add_library(racer_common STATIC error.cpp atomic_file.cpp json_fields.cpp worker_pool.cpp rng.cpp text.cpp)
target_include_directories(racer_common PUBLIC ${PROJECT_SOURCE_DIR}/trainer)
target_link_libraries(racer_common PUBLIC nlohmann_json::nlohmann_json Threads::Threads PRIVATE racer_warnings)
