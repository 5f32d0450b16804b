// The gates of racer-phys's head over an interval (certify/physics_head_bounds.h): the enclosures
// contain every sampled value and every sampled slope, the one-sided slopes at the kinks included.
#include <algorithm>
#include <cmath>
#include <random>
#include <utility>

#include <gtest/gtest.h>

#include "certify/physics_head_bounds.h"
#include "models/physics_head.h"

namespace racer {
namespace {

TEST(PhysicsHeadBounds, GateValueAndSlopeEnclosuresAreSound) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-20, 60);
  const double lo = 10, hi = 25, w = 6;
  int kinks = 0;
  for (int k = 0; k < 2000; ++k) {
    double a = u(rng), b = u(rng);
    if (k % 10 == 0) a = b = (k % 20 == 0) ? lo - w : hi;  // a point box on a kink
    if (a > b) std::swap(a, b);
    const iv::Interval e = gate_bounds({a, b}, lo, hi, w), de = gate_slope_bounds({a, b}, lo, hi, w);
    for (int j = 0; j <= 20; ++j) {
      const double x = std::min(b, a + (b - a) * j / 20.0);  // inside [a, b] despite rounding
      ASSERT_TRUE(e.contains(envelope_gate(x, lo, hi, w))) << "[" << a << ", " << b << "] at " << x;
      ASSERT_TRUE(de.contains(envelope_gate_slope(x, lo, hi, w))) << "[" << a << ", " << b << "] at " << x;
    }
    // A point box on a kink: the slopes of both sides.
    if (a == b) {
      for (const double side : {-1e-9, 1e-9}) ASSERT_TRUE(de.contains(envelope_gate_slope(a + side, lo, hi, w))) << a;
      kinks += de.hi > de.lo ? 1 : 0;
    }
  }
  EXPECT_GT(kinks, 0);
  const iv::Interval none = gate_bounds({-1e9, 1e9}, lo, hi, INFINITY);
  EXPECT_EQ(none.lo, 1.0);
  EXPECT_EQ(none.hi, 1.0);
  const iv::Interval flat = gate_slope_bounds({-1e9, 1e9}, lo, hi, INFINITY);
  EXPECT_EQ(flat.lo, 0.0);
  EXPECT_EQ(flat.hi, 0.0);
}

}  // namespace
}  // namespace racer
