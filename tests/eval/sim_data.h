#pragma once
// Test data for the evaluator and the calibration: a follower driven by a known law behind a
// leader that visits low and high speeds, integrated exactly as the closed loop does (paper Euler,
// integrate_step). Data made this way is reproduced to rounding error by the same law in the closed
// loop, and the one-step target (v[t+1] - v[t]) / dt equals the law's acceleration, so
// calibration on it must return the law's parameters.
#include <algorithm>
#include <cmath>
#include <functional>
#include <numbers>
#include <string>
#include <vector>

#include "data/trajectory.h"
#include "eval/integrator.h"

namespace racer::testing {

// Leader: a slow cruise/step pattern from ~6 to ~28 m/s with superposed oscillations, so the
// equilibrium gap is seen at many speeds (that is what separates eta from tau).
inline double lead_speed(double t) {
  const double base = 17.0 + 9.0 * std::sin(2.0 * std::numbers::pi * t / 240.0);
  const double wobble = 2.0 * std::sin(2.0 * std::numbers::pi * t / 23.0) + 1.0 * std::sin(2.0 * std::numbers::pi * t / 7.0);
  const double step = (std::fmod(t, 120.0) < 60.0) ? 1.5 : -1.5;
  return std::max(0.0, base + wobble + step);
}

using Law = std::function<double(double s, double v, double vl)>;

inline Trajectory simulate_follower(const Law& law, std::size_t rows, double s0, double v0,
                                    Integrator method = Integrator::kPaperEuler, double dt = 0.1) {
  Trajectory d;
  d.source = "test:simulated";
  d.dt = dt;
  double s = s0, v = v0;
  for (std::size_t i = 0; i < rows; ++i) {
    const double t = static_cast<double>(i) * dt;
    const double vl = lead_speed(t);
    d.t.push_back(t);
    d.vl.push_back(vl);
    d.v.push_back(v);
    d.s.push_back(s);
    const double a = law(s, v, vl);
    integrate_step(method, dt, a, vl, lead_speed(t + dt), s, v);
  }
  return d;
}

// The same behind a given leader speed series (e.g. another simulated follower: a platoon).
inline Trajectory simulate_behind(const Law& law, const std::vector<double>& lead, double s0, double v0,
                                  Integrator method = Integrator::kPaperEuler, double dt = 0.1) {
  Trajectory d;
  d.source = "test:simulated";
  d.dt = dt;
  double s = s0, v = v0;
  for (std::size_t i = 0; i < lead.size(); ++i) {
    d.t.push_back(static_cast<double>(i) * dt);
    d.vl.push_back(lead[i]);
    d.v.push_back(v);
    d.s.push_back(s);
    const double a = law(s, v, lead[i]);
    integrate_step(method, dt, a, lead[i], i + 1 < lead.size() ? lead[i + 1] : lead[i], s, v);
  }
  return d;
}

}  // namespace racer::testing
