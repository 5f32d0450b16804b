#pragma once
// Test data for the trainer: an OVRV follower behind a leader whose speed wanders smoothly, on a
// 10 Hz grid. The true law is known and rational (da/dv = -k1 tau < 0, da/ds = k1 > 0,
// da/dr = k2 > 0), so a short training must fit it well, and RDC rates have a known truth.
#include <cmath>
#include <cstdint>
#include <string>

#include "data/trajectory.h"
#include "models/ovrv.h"
#include "common/rng.h"

namespace racer::test {

inline Trajectory ovrv_trajectory(std::size_t n, std::uint64_t seed = 1, OvrvParams p = {0.2, 0.4, 4.0, 1.2},
                                  double noise_accel = 0.0) {
  Trajectory tr;
  tr.source = "test:ovrv:seed=" + std::to_string(seed);
  tr.dt = 0.1;
  SeededRng rng(seed);
  double vl = 15, v = 14, s = 4 + 1.2 * 14 + 2;
  double lead_accel = 0;
  for (std::size_t i = 0; i < n; ++i) {
    tr.t.push_back(0.1 * static_cast<double>(i));
    tr.vl.push_back(vl);
    tr.v.push_back(v);
    tr.s.push_back(s);
    // Leader: mean-reverting random acceleration around 15 m/s, smooth enough to follow.
    lead_accel = 0.95 * lead_accel + 0.1 * (rng.uniform() - 0.5) * 2.0 + 0.01 * (15 - vl);
    const double a = ovrv_acceleration(p.k1, p.k2, p.eta, p.tau, s, v, vl - v) +
                     noise_accel * (rng.uniform() - 0.5) * 2.0;
    s += (vl - v) * tr.dt;
    vl = std::max(0.0, vl + lead_accel * tr.dt);
    v = std::max(0.0, v + a * tr.dt);
  }
  return tr;
}

}  // namespace racer::test
