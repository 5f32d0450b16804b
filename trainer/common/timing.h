#pragma once
// Wall-clock seconds since a steady_clock time point: what progress lines, ETAs and the
// controller's per-stage timings read.
#include <chrono>

namespace racer {

inline double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace racer
