#include "certify/physics_head_bounds.h"

#include <algorithm>
#include <cfloat>
#include <cmath>

namespace racer {
namespace {

using iv::Interval;
using iv::inverse;

constexpr double kRel = 8 * DBL_EPSILON;  // a few roundings, with margin

Interval point(double x) { return {x, x}; }

Interval neg(Interval a) { return {-a.hi, -a.lo}; }  // exact

// An enclosure of a product or quotient of exact doubles computed with a few roundings (no
// cancellation, so the error is relative to the result).
Interval widened(double lo, double hi) { return {iv::down(lo, kRel, DBL_MIN), iv::up(hi, kRel, DBL_MIN)}; }

Interval hull(Interval a, Interval b) { return {std::min(a.lo, b.lo), std::max(a.hi, b.hi)}; }

Interval sub(Interval a, Interval b) { return iv::add(a, neg(b)); }

// The ACC law's pieces over intervals (models/acc.h), in interval arithmetic: their sums cancel,
// so a rounding is not relative to the result. e = s - s0 - T v.
Interval gap_error(const AccParams& p, Interval s, Interval v) { return sub(s, iv::add(point(p.s0), iv::mul(point(p.T), v))); }
Interval gap_law(const AccParams& p, Interval s, Interval v, Interval r) {
  const Interval e = gap_error(p, s, v);
  const Interval e_neg{std::min(e.lo, 0.0), std::min(e.hi, 0.0)}, r_neg{std::min(r.lo, 0.0), std::min(r.hi, 0.0)};
  return iv::add(iv::add(iv::mul(point(p.k_s), e), iv::mul(point(p.k_v), r)),
                 iv::add(iv::mul(point(p.k_ca_s), e_neg), iv::mul(point(p.k_ca_v), r_neg)));
}
// a_max - r^2 / max(s - s0, 0.1) at a point (s, r) with r < 0; a_max where r >= 0.
Interval closing_brake(const AccParams& p, double s, double r) {
  if (!(r < 0)) return point(p.a_max);
  const Interval d = sub(point(s), point(p.s0));
  const Interval room{std::max(d.lo, kClosingBrakeMinGap), std::max(d.hi, kClosingBrakeMinGap)};
  return sub(point(p.a_max), iv::mul(iv::mul(point(r), point(r)), inverse(room)));
}

void bound_acc_head(const PhysicsHead& h, const Interval (&x)[3], NetDerivativeBounds& b) {
  const AccParams& p = h.acc;
  const Interval v = x[0], s = x[1], r = x[2];
  const Interval u = iv::mul(inverse(h.bound), b.a);  // c / B
  const Interval T = iv::tanh(u), S2 = iv::dtanh(u);
  const Interval corr = iv::mul(point(h.bound), T);
  // The gap law is non-decreasing in s and r and non-increasing in v, the brake non-decreasing in s
  // and r: each piece's range is spanned by its values at two corners (each an enclosure).
  const Interval gap{gap_law(p, point(s.lo), point(v.hi), point(r.lo)).lo, gap_law(p, point(s.hi), point(v.lo), point(r.hi)).hi};
  const Interval U = iv::add(gap, corr);
  const Interval brake{closing_brake(p, s.lo, r.lo).lo, closing_brake(p, s.hi, r.hi).hi};
  // The speed law k_set (v_set - v) holds for ANY set speed, the driver's (CfState::set_speed; the
  // road's in SUMO), not only the calibrated one: it may take any value anywhere. So it can always
  // act, the lower limit -b_max can always bind, and the value's lower end is -b_max.
  b.a = {-p.b_max, std::clamp(std::min(U.hi, brake.hi), -p.b_max, p.a_max)};
  const bool gap_can = U.lo <= brake.hi;
  const bool brake_can = r.lo < 0 && brake.lo <= U.hi;
  // The gap law's slopes: the collision-avoidance gains add where e = s - s0 - T v or r can be < 0.
  const Interval e = gap_error(p, s, v);
  const Interval ks = widened(p.k_s + (e.hi < 0 ? p.k_ca_s : 0.0), p.k_s + (e.lo <= 0 ? p.k_ca_s : 0.0));
  const Interval kv = widened(p.k_v + (r.hi < 0 ? p.k_ca_v : 0.0), p.k_v + (r.lo <= 0 ? p.k_ca_v : 0.0));
  const Interval g_gap[3] = {neg(iv::mul(point(p.T), ks)), ks, kv};
  // The closing brake a_max - r^2 / room, room = max(s - s0, 0.1): d/ds = r^2 / room^2 (0 within
  // the last 0.1 m), d/dr = -2 r / room; both in [0, their largest at r.lo and the smallest room].
  const double room_min = std::max(sub(point(s.lo), point(p.s0)).lo, kClosingBrakeMinGap);
  const double r_neg = std::min(r.lo, 0.0);
  // (Exactly 0 below: both slopes are >= 0 by their form, and a widened 0 would read as negative.)
  const Interval g_brake[3] = {{0, 0},
                               {0, iv::up(r_neg * r_neg / (room_min * room_min), kRel, DBL_MIN)},
                               {0, iv::up(-2 * r_neg / room_min, kRel, DBL_MIN)}};
  // The safe speed k_safe (v_safe - v) may act anywhere (it binds where the gap is short for the
  // speed): its slopes k_safe (vl / R - 1) in [-k_safe, 0], k_safe b / R in [0, k_safe / t_r] (R >= b
  // t_r) and k_safe vl / R in [0, k_safe] (R >= vl), models/acc.h; with the speed law's slope and a
  // limit's 0, always in the hull. (Their signs are the constraints', so they cost no proof.)
  const Interval g_always[3] = {{-std::max(p.k_set, kSafeGain), 0},
                                {0, iv::up(kSafeGain / kSafeReactionTime, kRel, DBL_MIN)},
                                {0, kSafeGain}};
  for (auto& set : b.d) {
    for (std::size_t j = 0; j < 3; ++j) {
      Interval out = g_always[j];
      if (gap_can) out = hull(out, iv::add(g_gap[j], iv::mul(S2, set[j])));
      if (brake_can) out = hull(out, g_brake[j]);
      set[j] = out;
    }
  }
}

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
  if (h.law == PhysicsLaw::kAcc) return bound_acc_head(h, x, b);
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
