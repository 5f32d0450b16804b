#pragma once
// Gipps (1981), the other physical baseline the paper compares with. Gipps gives the speed the
// follower will have one reaction time tau from now, the smaller of a free-road and a safe speed:
//   v_acc  = v + 2.5 a tau (1 - v/v0) sqrt(0.025 + v/v0)
//   v_safe = -b tau + sqrt(b^2 tau^2 + b (2 (s - s0) - v tau + vl^2 / b_hat))
// (b, b_hat > 0: own and assumed leader braking; s0: jam gap incl. the safety margin). Our
// simulators step every dt (0.1 s) rather than every tau, so the model returns the constant
// acceleration that reaches that speed after tau:  a = (min(v_acc, v_safe) - v) / tau.
// An impossible situation (negative radicand: the gap is already too short to stop behind a
// braking leader) gives sqrt(0), i.e. the hardest braking the law knows, instead of NaN.
// The law is a template so Ceres can differentiate it (calibrate/) and the runtime can evaluate it
// in double; both see the same formula.
#include <cmath>
#include <memory>
#include <string>

#include "common/json_fields.h"
#include "models/car_following_model.h"

namespace racer {

struct GippsParams {
  double a = 1.5;      // maximum acceleration, m/s^2
  double b = 3.0;      // the follower's most severe braking (positive), m/s^2
  double b_hat = 3.0;  // the leader's braking the follower assumes (positive), m/s^2
  double v0 = 33.3;    // desired speed, m/s
  double tau = 0.8;    // reaction time, s
  double s0 = 3.0;     // jam gap (bumper to bumper, with the safety margin), m
};

template <class T>
inline T gipps_acceleration(const T& a_max, const T& b, const T& b_hat, const T& v0, const T& tau, const T& s0,
                            const T& s, const T& v, const T& vl) {
  using std::sqrt;
  const T ratio = v / v0;
  T free_root = T(0.025) + ratio;
  free_root = free_root > T(0.0) ? sqrt(free_root) : T(0.0);
  const T v_acc = v + T(2.5) * a_max * tau * (T(1.0) - ratio) * free_root;
  const T radicand = b * b * tau * tau + b * (T(2.0) * (s - s0) - v * tau + vl * vl / b_hat);
  // sqrt'(0) is infinite: branch to a constant so Ceres' derivatives stay finite.
  const T root = radicand > T(0.0) ? sqrt(radicand) : T(0.0);
  const T v_safe = -b * tau + root;
  const T v_next = v_acc < v_safe ? v_acc : v_safe;
  return (v_next - v) / tau;
}

class GippsModel final : public CarFollowingModel {
 public:
  explicit GippsModel(GippsParams p) : p_(p) {}
  std::string kind() const override { return "gipps"; }
  bool defined_everywhere() const override { return true; }  // a law: no training envelope to leave
  double acceleration(std::span<const CfState> history) const override {
    const CfState& x = history.back();
    return gipps_acceleration(p_.a, p_.b, p_.b_hat, p_.v0, p_.tau, p_.s0, x.s, x.v, x.vl);
  }
  nlohmann::json params_json() const override {
    return {{"a", p_.a}, {"b", p_.b}, {"b_hat", p_.b_hat}, {"v0", p_.v0}, {"tau", p_.tau}, {"s0", p_.s0}};
  }
  std::unique_ptr<CarFollowingModel> clone() const override { return std::make_unique<GippsModel>(p_); }
  const GippsParams& params() const { return p_; }

  // a, b, b_hat, v0 and tau divide or scale square roots: they must be positive.
  static std::unique_ptr<CarFollowingModel> from_json(const nlohmann::json& params, const JsonFields& f) {
    GippsParams p;
    p.a = f.number(params, "a");
    p.b = f.number(params, "b");
    p.b_hat = f.number(params, "b_hat");
    p.v0 = f.number(params, "v0");
    p.tau = f.number(params, "tau");
    p.s0 = f.number(params, "s0");
    if (p.a <= 0.0) f.fail("a", "must be > 0 (maximum acceleration, m/s^2)");
    if (p.b <= 0.0) f.fail("b", "must be > 0 (own braking, m/s^2)");
    if (p.b_hat <= 0.0) f.fail("b_hat", "must be > 0 (assumed leader braking, m/s^2)");
    if (p.v0 <= 0.0) f.fail("v0", "must be > 0 (desired speed, m/s)");
    if (p.tau <= 0.0) f.fail("tau", "must be > 0 (reaction time, s)");
    if (p.s0 < 0.0) f.fail("s0", "must be >= 0 (jam gap, m)");
    return std::make_unique<GippsModel>(p);
  }

 private:
  GippsParams p_;
};

}  // namespace racer
