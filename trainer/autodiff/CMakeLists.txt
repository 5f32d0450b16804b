# Reverse-mode autodiff over batched Eigen matrices (tape, ops, LSTM building blocks and tangents).
# Note on speed: the op kernels are ~2-3x faster with the build machine's SIMD (-march=native:
# AVX2/AVX-512 instead of SSE2), but that flag must then be set for the whole project: Eigen's
# heap alignment (EIGEN_MAX_ALIGN_BYTES) changes with it, and mixing translation units built with
# and without it crashes when one frees a matrix the other allocated.
add_library(racer_autodiff STATIC tape.cpp ops.cpp layers.cpp)
target_link_libraries(racer_autodiff PUBLIC racer_common Eigen3::Eigen PRIVATE racer_warnings)
