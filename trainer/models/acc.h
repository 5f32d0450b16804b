#pragma once
// "acc": a constant-time-gap ACC with a set speed, the physics of a plausible ACC car. OVRV (the
// paper's law) fitted to OpenACC runs often comes out with tau = 0 (no time-gap policy: the same
// gap at every speed) and almost no spacing control, and it has no set speed: it accelerates
// without bound into an open road. A commercial ACC does three things, in the spirit of SUMO's
// MSCFModel_ACC (Milanes & Shladover 2014; Xiao, Wang & van Arem 2017):
//   speed control        a_speed = k_set (v_set - v)                        the set speed
//   gap control/closing  a_gap   = k_s e + k_v r                           e = s - s0 - T v
//   collision avoidance           + k_ca_s min(e, 0) + k_ca_v min(r, 0)     stronger when too close
//                                                                           or closing in
//   closing brake         a_brake = a_max - 2 n,  n = (v - vl)^2 / (2 max(s - s0, 0.1))  while
//                         closing in (r < 0), a_max otherwise. n is the constant deceleration that
//                         matches the leader's speed before the gap shrinks to s0 (kinematics); the
//                         cap brakes at least that hard wherever it exceeds a_max (a_max - 2 n <= -n
//                         iff n >= a_max), except within the last 0.1 m over s0, where the room is
//                         held at 0.1 m (there b_max binds in practice), and fades continuously to no
//                         cap at r = 0: the last line of collision avoidance, which the gap law's
//                         gains alone leave to the driver
//   safe speed            a_safe = k_safe (v_safe - v),  v_safe = -b t_r + sqrt((b t_r)^2 + vl^2
//                         + 2 b max(s - s0, 0)),  b = b_max, vl = max(v + r, 0): toward the fastest
//                         speed from which, after a reaction time t_r, the car can still stop behind
//                         a leader that brakes as hard as it can itself (Gipps 1981; SUMO's Krauss
//                         safe speed). The closing brake assumes a leader at constant speed; this
//                         piece does not. Without it ten copies of a string-unstable AstaZero car
//                         amplified a braking lead into a chain of emergency stops, each car
//                         needing to out-brake the one ahead, and collided (docs/results.md). At
//                         equal speeds it binds only below a time gap of t_r (v_safe >= v iff
//                         s - s0 >= v t_r), so it leaves the gap law alone wherever a real ACC keeps
//                         its gap. t_r and k_safe are fixed (like k_set): car following does not
//                         identify them
// and arbitrates them:   a = clamp(min(a_speed, a_gap, a_brake, a_safe), -b_max, a_max).
// SUMO switches between its modes on thresholds (a discontinuous command); here the modes are
// combined so the law is continuous and RATIONAL by construction: every piece is non-decreasing
// in s and r and non-increasing in v when all gains and T are >= 0 (min(e, 0) and min(r, 0) are
// non-decreasing in their argument; a_brake depends on s and r only, with da/ds = r^2 / d^2 >= 0
// and da/dr = -2 r / d >= 0 for r < 0; a_safe has da/ds = k_safe b / R >= 0, da/dr = k_safe vl / R
// >= 0 and da/dv = k_safe (vl / R - 1) <= 0, R = the square root >= vl), and min and clamp keep
// those signs. So
//   da/dv in {-k_set, -T (k_s [+ k_ca_s]), [-k_safe, 0], 0},  da/ds >= 0,  da/dr >= 0.
// The gap law alone (a_gap, before the speed law and the limits) has slopes of at least
// (T k_s, k_s, k_v) in magnitude everywhere: what lets a learned model be blended into it
// (models/support_blend.h). Loading requires T, k_s, k_v, k_set > 0 for that reason, and every
// other gain >= 0.
// The law is a template so Ceres can differentiate it (calibrate/) and the runtime evaluate it in
// double; both see the same formula.
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <memory>
#include <string>

#include "common/json_fields.h"
#include "models/car_following_model.h"

namespace racer {

struct AccParams {
  double T = 1.2;       // time gap, s
  double s0 = 3.0;      // standstill gap (bumper to bumper), m
  double k_s = 0.15;    // gap-error gain, 1/s^2
  double k_v = 0.4;     // relative-speed gain, 1/s
  double k_ca_s = 0.2;  // extra gap gain while closer than the desired gap (e < 0), 1/s^2
  double k_ca_v = 0.3;  // extra relative-speed gain while closing in (r < 0), 1/s
  double v_set = 33.3;  // set speed, m/s
  double k_set = 0.4;   // speed-control gain, 1/s (SUMO's ACC default)
  double a_max = 2.0;   // largest acceleration it commands, m/s^2
  double b_max = 6.0;   // hardest braking it commands (positive), m/s^2
};

// The gap law (gap control, gap closing and collision avoidance in one continuous piecewise-linear
// function of e and r).
template <class T>
inline T acc_gap_law(const T& time_gap, const T& s0, const T& k_s, const T& k_v, const T& k_ca_s, const T& k_ca_v,
                     const T& s, const T& v, const T& r) {
  const T e = s - s0 - time_gap * v;
  const T e_neg = e < T(0.0) ? e : T(0.0);
  const T r_neg = r < T(0.0) ? r : T(0.0);
  return k_s * e + k_v * r + k_ca_s * e_neg + k_ca_v * r_neg;
}

// The closing brake's cap a_max - 2 n (see the top of this file); a_max while not closing in.
inline constexpr double kClosingBrakeMinGap = 0.1;  // m of gap left over s0 below which it is "at s0"
template <class T>
inline T acc_closing_brake(const T& s0, const T& a_max, const T& s, const T& r) {
  if (!(r < T(0.0))) return a_max;
  const T d = s - s0;
  const T room = d > T(kClosingBrakeMinGap) ? d : T(kClosingBrakeMinGap);
  return a_max - (r * r) / room;  // a_max - 2 n, n = r^2 / (2 room)
}

// The safe-speed piece k_safe (v_safe - v) (see the top of this file).
inline constexpr double kSafeReactionTime = 0.5;  // t_r, s: an ACC's sensing and actuation latency
inline constexpr double kSafeGain = 5.0;          // k_safe, 1/s: reaches v_safe within a few steps
template <class T>
inline T acc_safe_speed_law(const T& s0, const T& b_max, const T& s, const T& v, const T& r) {
  using std::sqrt;  // ceres::Jet's by argument-dependent lookup
  const T vl = v + r > T(0.0) ? v + r : T(0.0);
  const T room = s - s0 > T(0.0) ? s - s0 : T(0.0);
  const T bt = b_max * kSafeReactionTime;
  const T v_safe = sqrt(bt * bt + vl * vl + T(2.0) * b_max * room) - bt;
  return kSafeGain * (v_safe - v);
}

// The whole law: the smallest of speed control, the gap law, the closing brake and the safe speed,
// within the acceleration limits.
template <class T>
inline T acc_acceleration(const T& time_gap, const T& s0, const T& k_s, const T& k_v, const T& k_ca_s,
                          const T& k_ca_v, const T& v_set, const T& k_set, const T& a_max, const T& b_max,
                          const T& s, const T& v, const T& r) {
  const T a_gap = acc_gap_law(time_gap, s0, k_s, k_v, k_ca_s, k_ca_v, s, v, r);
  const T a_speed = k_set * (v_set - v);
  T a = a_speed < a_gap ? a_speed : a_gap;
  const T a_brake = acc_closing_brake(s0, a_max, s, r);
  if (a_brake < a) a = a_brake;
  const T a_safe = acc_safe_speed_law(s0, b_max, s, v, r);
  if (a_safe < a) a = a_safe;
  if (a > a_max) a = a_max;
  if (a < -b_max) a = -b_max;
  return a;
}

inline double acc_gap_law(const AccParams& p, double s, double v, double r) {
  return acc_gap_law(p.T, p.s0, p.k_s, p.k_v, p.k_ca_s, p.k_ca_v, s, v, r);
}
// The set speed that acts: the driver's (`set_speed`, CfState::set_speed: the road's in SUMO) where
// one is given, else the calibrated v_set. Why: test-track runs that never cruise do not identify
// v_set (calibration leaves it at the fastest speed seen), and on a faster road that
// number would make the car a moving bottleneck; a driver sets an ACC to the road.
// +inf: no set speed binds (the equilibrium analyses of sumo_cf/measure/string_stability.h, which
// study following below the set speed, whatever the road sets it to).
inline double acc_set_speed(const AccParams& p, double set_speed) { return set_speed > 0 ? set_speed : p.v_set; }
inline double acc_speed_law(const AccParams& p, double v, double set_speed = std::numeric_limits<double>::quiet_NaN()) {
  return p.k_set * (acc_set_speed(p, set_speed) - v);
}
// The final arbitration, shared with the blend: min with the speed law, the closing brake and the
// safe speed, then the limits. Every argument enters monotonically, so a rational `a_gap` gives a rational result,
// whatever the set speed.
inline double acc_arbitrate(const AccParams& p, double a_gap, double s, double v, double r,
                            double set_speed = std::numeric_limits<double>::quiet_NaN()) {
  // A NaN gap term (a learned correction that failed) stays NaN, which releases the car; std::min
  // would drop it wherever it is not the first argument.
  if (std::isnan(a_gap)) return a_gap;
  const double a = std::min({acc_speed_law(p, v, set_speed), a_gap, acc_closing_brake(p.s0, p.a_max, s, r),
                             acc_safe_speed_law(p.s0, p.b_max, s, v, r)});
  return std::clamp(a, -p.b_max, p.a_max);
}
inline double acc_acceleration(const AccParams& p, double s, double v, double r,
                               double set_speed = std::numeric_limits<double>::quiet_NaN()) {
  return acc_arbitrate(p, acc_gap_law(p, s, v, r), s, v, r, set_speed);
}
// The smallest magnitude of the gap law's slopes in (v, s, r): |da_gap/dv| >= T k_s, da_gap/ds >=
// k_s, da_gap/dr >= k_v everywhere.
inline std::array<double, 3> acc_gap_law_min_slopes(const AccParams& p) { return {p.T * p.k_s, p.k_s, p.k_v}; }

// The equilibrium behind a leader at steady speed v (r = 0, a = 0): s = s0 + T v while v is below
// the set speed (the gap law's zero; e = 0 there, so the collision-avoidance terms vanish).
inline double acc_equilibrium_gap(const AccParams& p, double v) { return p.s0 + p.T * v; }

inline nlohmann::json acc_params_to_json(const AccParams& p) {
  return {{"T", p.T},         {"s0", p.s0},       {"k_s", p.k_s},     {"k_v", p.k_v},     {"k_ca_s", p.k_ca_s},
          {"k_ca_v", p.k_ca_v}, {"v_set", p.v_set}, {"k_set", p.k_set}, {"a_max", p.a_max}, {"b_max", p.b_max}};
}
// Validates every field (finite; T, k_s, k_v, k_set, v_set, a_max, b_max > 0; s0, k_ca_s, k_ca_v
// >= 0), naming the one that is wrong: a hand-edited file cannot claim a rational law it is not.
inline AccParams acc_params_from_json(const nlohmann::json& params, const JsonFields& f) {
  AccParams p;
  struct Field {
    const char* name;
    double* value;
    bool strictly_positive;
    const char* why;
  };
  const Field fields[] = {
      {"T", &p.T, true, "time gap, s: da/dv = -T k_s"},
      {"s0", &p.s0, false, "standstill gap, m"},
      {"k_s", &p.k_s, true, "gap gain, 1/s^2: da/ds = k_s"},
      {"k_v", &p.k_v, true, "relative-speed gain, 1/s: da/dr = k_v"},
      {"k_ca_s", &p.k_ca_s, false, "collision-avoidance gap gain, 1/s^2"},
      {"k_ca_v", &p.k_ca_v, false, "collision-avoidance relative-speed gain, 1/s"},
      {"v_set", &p.v_set, true, "set speed, m/s"},
      {"k_set", &p.k_set, true, "speed-control gain, 1/s"},
      {"a_max", &p.a_max, true, "maximum acceleration, m/s^2"},
      {"b_max", &p.b_max, true, "maximum braking (positive), m/s^2"},
  };
  for (const Field& x : fields) {
    *x.value = f.number(params, x.name);
    if (x.strictly_positive ? !(*x.value > 0) : !(*x.value >= 0)) {
      f.fail(x.name, std::string("must be ") + (x.strictly_positive ? "> 0" : ">= 0") + " (" + x.why + ")");
    }
  }
  return p;
}

class AccModel final : public CarFollowingModel {
 public:
  explicit AccModel(AccParams p) : p_(p) {}
  std::string kind() const override { return "acc"; }
  bool defined_everywhere() const override { return true; }
  double acceleration(std::span<const CfState> history) const override {
    const CfState& x = history.back();
    return acc_acceleration(p_, x.s, x.v, x.r(), x.set_speed);
  }
  nlohmann::json params_json() const override { return acc_params_to_json(p_); }
  std::unique_ptr<CarFollowingModel> clone() const override { return std::make_unique<AccModel>(p_); }
  const AccParams& params() const { return p_; }

  static std::unique_ptr<CarFollowingModel> from_json(const nlohmann::json& params, const JsonFields& f) {
    return std::make_unique<AccModel>(acc_params_from_json(params, f));
  }

 private:
  AccParams p_;
};

}  // namespace racer
