#pragma once
// The closed-loop rollout, written once. The evaluator runs it in double with any
// CarFollowingModel; the trajectory calibration runs the very same code with Ceres Jets, so the
// objective Ceres minimises is exactly the spacing error the evaluator reports.
//
// Protocol (the PyTorch reference's closed_loop(), ../shared/reference/racer_ref.py): on rows
// [lo, hi) the first `warmup` rows are the true history; for j = warmup-1 .. m-2 (m = hi - lo, j
// relative to lo) the model reads the window of its OWN simulated states ending at row j
// (simulated s and v, the true leader speed), a non-finite acceleration becomes 0, and
// integrate_step() moves row j to row j+1. Rows warmup .. m-1 are the simulated rows.
#include <cmath>
#include <cstddef>
#include <span>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

#include "data/trajectory.h"
#include "eval/integrator.h"
#include "models/car_following_model.h"

namespace racer {

// CfState for any scalar (Ceres Jets); in double the rollout uses CfState itself so a model's
// acceleration() reads the simulated window without a copy.
template <class T>
struct CfStateT {
  T s{};
  T v{};
  T vl{};
  T r() const { return vl - v; }
};
template <class T>
using RolloutState = std::conditional_t<std::is_same_v<T, double>, CfState, CfStateT<T>>;

struct RolloutSpan {
  std::size_t lo = 0;
  std::size_t hi = 0;  // exclusive
  int warmup = 10;     // true history rows at the start (>= the model's history length)
  int history = 1;     // states the model reads per step
};

// Throws std::invalid_argument (a programming error: callers check their data first) unless the
// span holds the warm-up plus at least one simulated row and the history fits in the warm-up.
inline void check_rollout_span(const Trajectory& d, const RolloutSpan& span) {
  if (span.history < 1 || span.warmup < span.history) {
    throw std::invalid_argument("rollout: need 1 <= history <= warmup");
  }
  if (span.hi > d.size() || span.lo >= span.hi || span.hi - span.lo < static_cast<std::size_t>(span.warmup) + 1) {
    throw std::invalid_argument("rollout: rows [" + std::to_string(span.lo) + ", " + std::to_string(span.hi) +
                                ") do not hold " + std::to_string(span.warmup) + " warm-up rows plus one step");
  }
}

// accel(std::span<const RolloutState<T>> window) -> T: the model.
// on_step(j, a, finite, states): called after step j; states[j+1] is the new simulated state, `a` the
// acceleration applied (0 if the model's was non-finite, then finite == false).
// `states` is scratch the caller may reuse between rollouts (resized here).
template <class T, class AccelFn, class StepFn>
void rollout(const Trajectory& d, const RolloutSpan& span, Integrator method, bool clamp_v,
             std::vector<RolloutState<T>>& states, AccelFn&& accel, StepFn&& on_step) {
  check_rollout_span(d, span);
  const std::size_t m = span.hi - span.lo;
  states.resize(m);
  // Rows past the warm-up are overwritten before they are read; starting them from the data keeps
  // the buffer well defined.
  for (std::size_t j = 0; j < m; ++j) {
    states[j].s = T(d.s[span.lo + j]);
    states[j].v = T(d.v[span.lo + j]);
    states[j].vl = T(d.vl[span.lo + j]);
  }
  const std::size_t h = static_cast<std::size_t>(span.history);
  for (std::size_t j = static_cast<std::size_t>(span.warmup) - 1; j + 1 < m; ++j) {
    const std::span<const RolloutState<T>> window(states.data() + (j + 1 - h), h);
    T a = accel(window);
    using std::isfinite;
    const bool finite = isfinite(a);
    if (!finite) a = T(0.0);
    T s = states[j].s;
    T v = states[j].v;
    integrate_step(method, d.dt, a, states[j].vl, states[j + 1].vl, s, v, clamp_v);
    states[j + 1].s = s;
    states[j + 1].v = v;
    on_step(j, a, finite, states);
  }
}

}  // namespace racer
