#include "certify/physics_head_bounds.h"

#include <algorithm>
#include <cfloat>
#include <cmath>

namespace racer {
namespace {

using iv::Interval;

constexpr double kRel = 8 * DBL_EPSILON;  // a few roundings, with margin

Interval point(double x) { return {x, x}; }

// 1 / x for x > 0, as an enclosure.
Interval inverse(double x) {
  const double y = 1.0 / x;
  return {iv::down(y, kRel, 0), iv::up(y, kRel, 0)};
}

Interval neg(Interval a) { return {-a.hi, -a.lo}; }  // exact

}  // namespace

Interval gate_bounds(Interval x, double lo, double hi, double w) {
  if (!std::isfinite(w)) return {1, 1};
  const auto e = [&](double at) { return envelope_gate(at, lo, hi, w); };
  // e rises to 1 on [lo, hi] and falls on both sides: its largest value over x is at the point of x
  // nearest to [lo, hi], its smallest at an end of x.
  const double largest = x.hi < lo ? e(x.hi) : x.lo > hi ? e(x.lo) : 1.0;
  const double smallest = std::min(e(x.lo), e(x.hi));
  return {std::max(0.0, iv::down(smallest, kRel, DBL_MIN)), std::min(1.0, iv::up(largest, kRel, DBL_MIN))};
}

Interval gate_slope_bounds(Interval x, double lo, double hi, double w) {
  if (!std::isfinite(w)) return {0, 0};
  const Interval inv = inverse(w);
  double s_lo = INFINITY, s_hi = -INFINITY;
  auto include = [&](Interval s) {
    s_lo = std::min(s_lo, s.lo);
    s_hi = std::max(s_hi, s.hi);
  };
  // Closed pieces, so a box touching a kink gets the slopes of both sides.
  if (x.hi >= lo - w && x.lo <= lo) include(inv);                      // rising ramp below lo
  if (x.hi >= hi && x.lo <= hi + w) include(neg(inv));                 // falling ramp above hi
  if (x.lo <= lo - w || x.hi >= hi + w || (x.hi >= lo && x.lo <= hi)) include({0, 0});  // flat
  return {s_lo, s_hi};
}

void bound_physics_head(const PhysicsHead& h, const StateBox& box, NetDerivativeBounds& b) {
  // X_phy order (v, s, r); StateBox order (s, v, r).
  const Interval x[3] = {{box.lo[1], box.hi[1]}, {box.lo[0], box.hi[0]}, {box.lo[2], box.hi[2]}};
  Interval e[3], de[3];
  for (std::size_t i = 0; i < 3; ++i) {
    e[i] = gate_bounds(x[i], h.lo[i], h.hi[i], h.ramp[i]);
    de[i] = gate_slope_bounds(x[i], h.lo[i], h.hi[i], h.ramp[i]);
  }
  const Interval E = iv::mul(e[0], iv::mul(e[1], e[2]));
  Interval DE[3];
  for (std::size_t j = 0; j < 3; ++j) {
    Interval others{1, 1};
    for (std::size_t k = 0; k < 3; ++k)
      if (k != j) others = iv::mul(others, e[k]);
    DE[j] = iv::mul(de[j], others);
  }
  // The physics: a_ovrv = k1 s - k1 tau v + k2 r - k1 eta, slopes g = (-k1 tau, k1, k2).
  const Interval k1tau = iv::mul(point(h.k1), point(h.tau));
  const Interval g[3] = {neg(k1tau), point(h.k1), point(h.k2)};
  Interval phys = iv::mul(g[0], x[0]);
  phys = iv::add(phys, iv::mul(g[1], x[1]));
  phys = iv::add(phys, iv::mul(g[2], x[2]));
  phys = iv::add(phys, neg(iv::mul(point(h.k1), point(h.eta))));

  const Interval u = iv::mul(inverse(h.bound), b.a);  // c / B
  const Interval T = iv::tanh(u), S2 = iv::dtanh(u);
  const Interval B = point(h.bound);
  b.a = iv::add(phys, iv::mul(B, iv::mul(E, T)));
  const Interval ES2 = iv::mul(E, S2);
  for (auto& set : b.d)
    for (std::size_t j = 0; j < 3; ++j) {
      const Interval through_net = iv::mul(ES2, set[j]);
      const Interval fade = iv::mul(B, iv::mul(T, DE[j]));
      set[j] = iv::add(g[j], iv::add(through_net, fade));
    }
}

}  // namespace racer
