#pragma once
// racer-phys: physics where the data ends. The network of net_spec.h (monotone X_phy path, an LSTM
// that reads the changes between PAST rows) no longer predicts the acceleration itself: its output c
// becomes a bounded correction of the car's calibrated physics. Two laws carry it:
//
// "acc" (what `train` builds): the car's ACC law (models/acc.h), corrected inside its arbitration,
//
//   a = arbitrate(a_gap(s, v, r) + B tanh(c / B), s, v, r),
//
// i.e. the gap law takes the correction and the set speed, the closing brake and the acceleration
// limits still bind on the sum. |correction| <= B everywhere. The head does not fade by itself:
// where the data ends is the support blend's job (runtime/support_blend.h), which narrows the band
// the learned command may leave the gap law by to 0 with the distance to the training support, in
// (v, z) and not by a box. Rational for ANY history: a_gap is monotone with the RDC signs, so is the
// correction by (1) below, their sum too, and arbitrate is non-decreasing in the gap term and keeps
// the signs in (s, v, r) (models/acc.h).
//
// "ovrv" (files made before the ACC law; kept so they still load and drive): a calibrated OVRV
// with a correction that fades out beyond the training envelope's box,
//
//   a = a_ovrv(s, v, r) + B e(v, s, r) tanh(c / B),   a_ovrv = k1 (s - eta - tau v) + k2 r,
//
// and e = e_v(v) e_s(s) e_r(r) with e_x = 1 inside the training envelope [lo_x, hi_x] of coordinate
// x and falling linearly to 0 over a ramp of width w_x outside it. Beyond the ramps the model IS
// the calibrated OVRV.
//
// Why the sum stays rational for ANY history and any weights on the sign pattern (the proof certify
// checks with intervals; X_phy order x in (v, s, r), physics slope g_x = -k1 tau, k1, k2):
//   da/dx = g_x + e sech^2(c/B) dc/dx + B tanh(c/B) de/dx.
// (1) The pattern makes dc/dx carry the sign the constraint wants (dc/dv <= 0, dc/ds >= 0,
//     dc/dr >= 0) and e sech^2 >= 0, so the middle term never works against the constraint. The
//     LSTM reads neither the current row nor a level (only changes between past rows), so x here is
//     at once the current state, X_phy and a persistent change of state (every row moved alike):
//     one derivative, and rational in all three senses.
// (2) The fade term (OVRV only) is the one a state-dependent gate adds, and it could: |B tanh(.)
//     de/dx| <= B |de/dx| <= B / w_x. The ramps are built with w_x = B / (kFadeShare |g_x|), so that
//     term is at most half the physics' own slope: da/dv <= -k1 tau / 2, da/ds >= k1 / 2, da/dr >=
//     k2 / 2. Where the physics has no slope (tau = 0 gives da/dv = 0, as the OpenACC fits often
//     do) there is nothing to absorb a fade, so the correction does not fade along that coordinate
//     (w = inf); it stays bounded by B there.
// (3) OVRV itself is rational iff k1, k2, k1 tau >= 0 (calibration keeps every parameter >= 0); the
//     ACC law is by construction when its gains and T are >= 0.
// Loading a racer-phys file re-checks (2) and (3), so a file cannot claim the guarantee without it.
#include <array>
#include <cmath>
#include <limits>
#include <optional>
#include <string>

#include "models/acc.h"

namespace racer {

enum class PhysicsLaw { kOvrv, kAcc };

struct PhysicsHead {
  PhysicsLaw law = PhysicsLaw::kOvrv;
  double k1 = 0, k2 = 0, eta = 0, tau = 0;  // kOvrv: the calibrated OVRV
  AccParams acc;                            // kAcc: the car's calibrated ACC law
  double bound = 1.0;                       // B, m/s^2
  // In X_phy order (v, s, r): the training envelope and the fade widths (+inf = no fade; always
  // for kAcc, whose fade is the support blend's).
  std::array<double, 3> lo{}, hi{}, ramp{};

  // kOvrv's physics slopes g_x in X_phy order: da_ovrv/dv, da_ovrv/ds, da_ovrv/dr.
  std::array<double, 3> slopes() const { return {-k1 * tau, k1, k2}; }
};

// The share of the physics slope the fade may use up (see (2) above).
inline constexpr double kFadeShare = 0.5;

// The head for a calibrated OVRV, an envelope and a bound: ramps w_x = B / (kFadeShare |g_x|).
inline PhysicsHead make_physics_head(double k1, double k2, double eta, double tau, double bound,
                                     const std::array<double, 3>& lo, const std::array<double, 3>& hi) {
  PhysicsHead h;
  h.k1 = k1;
  h.k2 = k2;
  h.eta = eta;
  h.tau = tau;
  h.bound = bound;
  h.lo = lo;
  h.hi = hi;
  const auto g = h.slopes();
  for (std::size_t i = 0; i < 3; ++i) {
    const double budget = std::abs(g[i]) * kFadeShare;  // the slope the fade may use
    h.ramp[i] = budget > 0 ? bound / budget : std::numeric_limits<double>::infinity();
  }
  return h;
}

// The head on a car's ACC law: no fade of its own (ramps +inf), the envelope recorded.
inline PhysicsHead make_acc_physics_head(const AccParams& acc, double bound, const std::array<double, 3>& lo,
                                         const std::array<double, 3>& hi) {
  PhysicsHead h;
  h.law = PhysicsLaw::kAcc;
  h.acc = acc;
  h.bound = bound;
  h.lo = lo;
  h.hi = hi;
  h.ramp.fill(std::numeric_limits<double>::infinity());
  return h;
}

// e_x and de_x/dx of one coordinate (one-sided at the kinks: the slope of the piece x is in, the
// inner one at lo and hi, the ramp's at lo - w and hi + w).
inline double envelope_gate(double x, double lo, double hi, double w) {
  if (!(w < std::numeric_limits<double>::infinity())) return 1.0;
  const double d = x < lo ? lo - x : x > hi ? x - hi : 0.0;
  return d >= w ? 0.0 : 1.0 - d / w;
}
inline double envelope_gate_slope(double x, double lo, double hi, double w) {
  if (!(w < std::numeric_limits<double>::infinity())) return 0.0;
  if (x < lo && x > lo - w) return 1.0 / w;
  if (x > hi && x < hi + w) return -1.0 / w;
  return 0.0;
}

// The three gates e_v, e_s, e_r at (v, s, r).
inline std::array<double, 3> envelope_gates(const PhysicsHead& h, double v, double s, double r) {
  const double x[3] = {v, s, r};
  std::array<double, 3> e{};
  for (std::size_t i = 0; i < 3; ++i) e[i] = envelope_gate(x[i], h.lo[i], h.hi[i], h.ramp[i]);
  return e;
}

// The physics alone (no correction) at (v, s, r).
inline double physics_acceleration(const PhysicsHead& h, double v, double s, double r) {
  if (h.law == PhysicsLaw::kAcc) return acc_acceleration(h.acc, s, v, r);
  return h.k1 * (s - h.eta - h.tau * v) + h.k2 * r;
}

// The gap the physics holds behind a leader at steady speed v (r = 0, a = 0).
inline double physics_equilibrium_gap(const PhysicsHead& h, double v) {
  if (h.law == PhysicsLaw::kAcc) return acc_equilibrium_gap(h.acc, v);
  return h.eta + h.tau * v;
}

// a for the network output c at the current state (v, s, r).
// set_speed: the ACC law's set speed (CfState::set_speed; NaN: its calibrated one; OVRV has none).
inline double physics_head_acceleration(const PhysicsHead& h, double v, double s, double r, double c,
                                        double set_speed = std::numeric_limits<double>::quiet_NaN()) {
  const double correction = h.bound * std::tanh(c / h.bound);
  if (h.law == PhysicsLaw::kAcc) {
    return acc_arbitrate(h.acc, acc_gap_law(h.acc, s, v, r) + correction, s, v, r, set_speed);
  }
  const auto e = envelope_gates(h, v, s, r);
  return physics_acceleration(h, v, s, r) + e[0] * e[1] * e[2] * correction;
}

// What would break the guarantee, as (field, message): a physics slope of the wrong sign, a bound
// that is not a positive number, an empty envelope, or a ramp steeper than the physics can absorb
// (B / w_x > |g_x|). nullopt when the head keeps the promise.
struct PhysicsHeadViolation {
  std::string field, message;
};
inline std::optional<PhysicsHeadViolation> physics_head_violation(const PhysicsHead& h) {
  const char* names[3] = {"v", "s", "r"};
  if (h.law == PhysicsLaw::kAcc) {
    const AccParams& p = h.acc;
    const double positive[] = {p.T, p.k_s, p.k_v, p.k_set, p.v_set, p.a_max, p.b_max};
    const char* positive_names[] = {"T", "k_s", "k_v", "k_set", "v_set", "a_max", "b_max"};
    for (std::size_t i = 0; i < 7; ++i) {
      if (!(std::isfinite(positive[i]) && positive[i] > 0)) return PhysicsHeadViolation{positive_names[i], "must be > 0"};
    }
    const double nonneg[] = {p.s0, p.k_ca_s, p.k_ca_v};
    const char* nonneg_names[] = {"s0", "k_ca_s", "k_ca_v"};
    for (std::size_t i = 0; i < 3; ++i) {
      if (!(std::isfinite(nonneg[i]) && nonneg[i] >= 0)) return PhysicsHeadViolation{nonneg_names[i], "must be >= 0"};
    }
    if (!(std::isfinite(h.bound) && h.bound > 0)) return PhysicsHeadViolation{"bound", "must be a positive number"};
    for (std::size_t i = 0; i < 3; ++i) {
      const std::string at = std::string("[") + names[i] + "]";
      if (!(std::isfinite(h.lo[i]) && std::isfinite(h.hi[i]) && h.lo[i] < h.hi[i])) {
        return PhysicsHeadViolation{"envelope" + at, "must be a finite range lo < hi"};
      }
      // The ACC head's proof has no fade term: the support blend fades it.
      if (std::isfinite(h.ramp[i])) return PhysicsHeadViolation{"ramp" + at, "must be null for law \"acc\" (it does not fade)"};
    }
    return std::nullopt;
  }
  if (!(std::isfinite(h.k1) && std::isfinite(h.k2) && std::isfinite(h.eta) && std::isfinite(h.tau))) {
    return PhysicsHeadViolation{"k1", "the OVRV parameters must be finite"};
  }
  if (!(h.k1 >= 0)) return PhysicsHeadViolation{"k1", "must be >= 0 (da/ds = k1)"};
  if (!(h.k2 >= 0)) return PhysicsHeadViolation{"k2", "must be >= 0 (da/dr = k2)"};
  if (!(h.tau >= 0)) return PhysicsHeadViolation{"tau", "must be >= 0 (da/dv = -k1 tau)"};
  if (!(std::isfinite(h.bound) && h.bound > 0)) return PhysicsHeadViolation{"bound", "must be a positive number"};
  const auto g = h.slopes();
  for (std::size_t i = 0; i < 3; ++i) {
    const std::string at = std::string("[") + names[i] + "]";
    if (!(std::isfinite(h.lo[i]) && std::isfinite(h.hi[i]) && h.lo[i] < h.hi[i])) {
      return PhysicsHeadViolation{"envelope" + at, "must be a finite range lo < hi"};
    }
    const double w = h.ramp[i];
    if (std::isnan(w) || !(w > 0)) return PhysicsHeadViolation{"ramp" + at, "must be > 0 (or null: no fade)"};
    // The fade may use at most the physics' own slope: B / w <= |g| (kFadeShare = 0.5 leaves half).
    if (std::isfinite(w) && h.bound / w > std::abs(g[i]) * (1 + 1e-12)) {
      return PhysicsHeadViolation{"ramp" + at, "fades faster (B / w = " + std::to_string(h.bound / w) +
                                                   ") than the physics slope " + std::to_string(std::abs(g[i])) +
                                                   " can absorb: the gate could break monotonicity"};
    }
  }
  return std::nullopt;
}

}  // namespace racer
