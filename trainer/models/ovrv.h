#pragma once
// OVRV (optimal velocity with relative velocity), paper §5.1:  a = k1 (s - eta - tau v) + k2 r.
// The law is written once as a template so Ceres can differentiate it (calibrate/) and the runtime
// can evaluate it in double; both see the same formula.
#include "models/car_following_model.h"
#include "common/json_fields.h"

namespace racer {

struct OvrvParams {
  double k1 = 0.1;   // gain on the gap error, 1/s^2
  double k2 = 0.3;   // gain on the relative speed, 1/s
  double eta = 5.0;  // standstill gap, m
  double tau = 1.5;  // time gap, s
};

template <class T>
inline T ovrv_acceleration(const T& k1, const T& k2, const T& eta, const T& tau, const T& s, const T& v,
                           const T& r) {
  return k1 * (s - eta - tau * v) + k2 * r;
}

class OvrvModel final : public CarFollowingModel {
 public:
  explicit OvrvModel(OvrvParams p) : p_(p) {}
  std::string kind() const override { return "ovrv"; }
  bool defined_everywhere() const override { return true; }  // a law: no training envelope to leave
  double acceleration(std::span<const CfState> history) const override {
    const CfState& x = history.back();
    return ovrv_acceleration(p_.k1, p_.k2, p_.eta, p_.tau, x.s, x.v, x.r());
  }
  nlohmann::json params_json() const override {
    return {{"k1", p_.k1}, {"k2", p_.k2}, {"eta", p_.eta}, {"tau", p_.tau}};
  }
  std::unique_ptr<CarFollowingModel> clone() const override { return std::make_unique<OvrvModel>(p_); }
  const OvrvParams& params() const { return p_; }

  static std::unique_ptr<CarFollowingModel> from_json(const nlohmann::json& params, const JsonFields& f) {
    OvrvParams p;
    p.k1 = f.number(params, "k1");
    p.k2 = f.number(params, "k2");
    p.eta = f.number(params, "eta");
    p.tau = f.number(params, "tau");
    return std::make_unique<OvrvModel>(p);
  }

 private:
  OvrvParams p_;
};

}  // namespace racer
