#include "measure/string_stability.h"

#include <cmath>
#include <limits>

namespace racer::sumo {
namespace {
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
}

double steady_acceleration(const CarFollowingModel& model, double s, double v, double vl) {
  const auto h = static_cast<std::size_t>(std::max(1, model.history_length()));
  // The set speed does not bind: an ACC follows below it, and in a traffic study it is the road's.
  std::vector<CfState> window(h, CfState{s, v, vl, std::numeric_limits<double>::infinity()});
  return model.acceleration(window);
}

double equilibrium_spacing(const CarFollowingModel& model, double v, const StringStabilityOptions& o) {
  double lo = o.s_lo, hi = o.s_hi;
  double a_lo = steady_acceleration(model, lo, v, v), a_hi = steady_acceleration(model, hi, v, v);
  if (!std::isfinite(a_lo) || !std::isfinite(a_hi) || (a_lo > 0.0) == (a_hi > 0.0)) return kNaN;
  // Rational models accelerate more the larger the gap, but bisection needs only the sign change.
  for (int it = 0; it < 100 && hi - lo > 1e-9; ++it) {
    const double mid = 0.5 * (lo + hi);
    const double a = steady_acceleration(model, mid, v, v);
    if (!std::isfinite(a)) return kNaN;
    if ((a > 0.0) == (a_lo > 0.0)) {
      lo = mid;
      a_lo = a;
    } else {
      hi = mid;
    }
  }
  return 0.5 * (lo + hi);
}

double equilibrium_speed(const CarFollowingModel& model, double s, double v_hi) {
  double lo = 0.0, hi = v_hi;
  const double a_lo = steady_acceleration(model, s, lo, lo), a_hi = steady_acceleration(model, s, hi, hi);
  if (!std::isfinite(a_lo) || !std::isfinite(a_hi)) return kNaN;
  if (a_lo <= 0.0) return 0.0;  // too close to move at all
  if (a_hi > 0.0) return kNaN;  // still accelerating at v_hi: no equilibrium in range
  for (int it = 0; it < 100 && hi - lo > 1e-9; ++it) {
    const double mid = 0.5 * (lo + hi);
    const double a = steady_acceleration(model, s, mid, mid);
    if (!std::isfinite(a)) return kNaN;
    (a > 0.0 ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

StringStabilityPoint string_stability_at(const CarFollowingModel& model, double v, const StringStabilityOptions& o) {
  StringStabilityPoint p;
  p.v = v;
  p.s = equilibrium_spacing(model, v, o);
  if (!std::isfinite(p.s)) {
    p.f_s = p.f_v = p.f_dv = p.lambda2 = kNaN;
    return p;
  }
  auto a = [&](double s, double vf, double vl) { return steady_acceleration(model, s, vf, vl); };
  const double s = p.s, hs = o.h_s, hv = std::min(o.h_v, std::max(1e-4, v));  // v - h >= 0
  p.f_s = (a(s + hs, v, v) - a(s - hs, v, v)) / (2.0 * hs);
  // f_v at constant dv: the leader's speed moves with the follower's.
  p.f_v = (a(s, v + hv, v + hv) - a(s, v - hv, v - hv)) / (2.0 * hv);
  p.f_dv = (a(s, v, v + hv) - a(s, v, v - hv)) / (2.0 * hv);
  p.lambda2 = std::abs(p.f_v) > 1e-12
                  ? p.f_s / (p.f_v * p.f_v * p.f_v) * (0.5 * p.f_v * p.f_v - p.f_dv * p.f_v - p.f_s)
                  : kNaN;
  return p;
}

std::vector<StringStabilityPoint> string_stability(const CarFollowingModel& model, const std::vector<double>& speeds,
                                                   const StringStabilityOptions& o) {
  std::vector<StringStabilityPoint> out;
  out.reserve(speeds.size());
  for (double v : speeds) out.push_back(string_stability_at(model, v, o));
  return out;
}

}  // namespace racer::sumo
