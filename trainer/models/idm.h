#pragma once
// IDM, the Intelligent Driver Model (Treiber, Hennecke & Helbing 2000), one of the physical
// baselines the paper compares with:
//   a = a_max (1 - (v/v0)^delta - (s*/s)^2),   s* = s0 + max(0, v T - v r / (2 sqrt(a_max b)))
// with r = vl - v. The max(0, .) on the dynamic part of the desired gap is SUMO's MSCFModel_IDM
// form, so a calibrated IDM behaves the same offline and in SUMO.
// The law is a template so Ceres can differentiate it (calibrate/) and the runtime can evaluate it
// in double; both see the same formula.
#include <cmath>
#include <memory>
#include <string>

#include "common/json_fields.h"
#include "models/car_following_model.h"

namespace racer {

struct IdmParams {
  double v0 = 33.3;    // desired speed, m/s
  double T = 1.5;      // desired time gap, s
  double s0 = 2.0;     // standstill gap, m
  double a = 1.0;      // maximum acceleration, m/s^2
  double b = 1.5;      // comfortable deceleration (positive), m/s^2
  double delta = 4.0;  // free-road exponent; fixed (not calibrated), as usual
};

template <class T>
inline T idm_acceleration(const T& v0, const T& time_gap, const T& s0, const T& a_max, const T& b, double delta,
                          const T& s, const T& v, const T& r) {
  using std::pow;
  using std::sqrt;
  T dynamic = v * time_gap - v * r / (T(2.0) * sqrt(a_max * b));
  if (dynamic < T(0.0)) dynamic = T(0.0);
  const T s_star = s0 + dynamic;
  const T gap_term = s_star / s;
  return a_max * (T(1.0) - pow(v / v0, delta) - gap_term * gap_term);
}

class IdmModel final : public CarFollowingModel {
 public:
  explicit IdmModel(IdmParams p) : p_(p) {}
  std::string kind() const override { return "idm"; }
  bool defined_everywhere() const override { return true; }  // a law: no training envelope to leave
  double acceleration(std::span<const CfState> history) const override {
    const CfState& x = history.back();
    return idm_acceleration(p_.v0, p_.T, p_.s0, p_.a, p_.b, p_.delta, x.s, x.v, x.r());
  }
  nlohmann::json params_json() const override {
    return {{"v0", p_.v0}, {"T", p_.T}, {"s0", p_.s0}, {"a", p_.a}, {"b", p_.b}, {"delta", p_.delta}};
  }
  std::unique_ptr<CarFollowingModel> clone() const override { return std::make_unique<IdmModel>(p_); }
  const IdmParams& params() const { return p_; }

  // Rejects values for which the law is undefined (v0, a, b must be positive: they divide or sit
  // under a square root), so a hand-edited file cannot make the controller produce NaN.
  static std::unique_ptr<CarFollowingModel> from_json(const nlohmann::json& params, const JsonFields& f) {
    IdmParams p;
    p.v0 = f.number(params, "v0");
    p.T = f.number(params, "T");
    p.s0 = f.number(params, "s0");
    p.a = f.number(params, "a");
    p.b = f.number(params, "b");
    p.delta = f.number(params, "delta");
    if (p.v0 <= 0.0) f.fail("v0", "must be > 0 (desired speed, m/s)");
    if (p.a <= 0.0) f.fail("a", "must be > 0 (maximum acceleration, m/s^2)");
    if (p.b <= 0.0) f.fail("b", "must be > 0 (comfortable deceleration, m/s^2)");
    if (p.T < 0.0) f.fail("T", "must be >= 0 (time gap, s)");
    if (p.s0 < 0.0) f.fail("s0", "must be >= 0 (standstill gap, m)");
    if (p.delta <= 0.0) f.fail("delta", "must be > 0 (free-road exponent)");
    return std::make_unique<IdmModel>(p);
  }

 private:
  IdmParams p_;
};

}  // namespace racer
