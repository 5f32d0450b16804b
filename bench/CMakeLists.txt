# Benchmarks print numbers (next to their yardsticks where there is one); nothing here is a test.
# Each benchmark brings its own <name>.cmake fragment so that adding one touches no shared file.
file(GLOB RACER_BENCH_FRAGMENTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cmake)
foreach(fragment ${RACER_BENCH_FRAGMENTS})
  include(${fragment})
endforeach()
