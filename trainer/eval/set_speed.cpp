#include "eval/set_speed.h"

#include <algorithm>
#include <cmath>

namespace racer {

double set_speed_accel(const SetSpeedControl& c, double v) {
  return std::clamp(c.gain * (c.v_set - v), -std::abs(c.decel_max), std::max(0.0, c.accel_max));
}

SetSpeedCommand follow_under_set_speed(const SetSpeedControl& c, double a_follow, double s, double v) {
  if (!std::isfinite(a_follow)) return {a_follow, false};
  const double a_free = set_speed_accel(c, v);
  const double band = std::clamp(c.band_m, 1e-9, std::max(1e-9, c.lookahead_m));
  const double u = std::clamp((s - (c.lookahead_m - band)) / band, 0.0, 1.0);
  const double faded = a_follow + u * std::max(0.0, a_free - a_follow);
  if (a_free <= faded) return {a_free, true};
  return {faded, u >= 0.5};
}

}  // namespace racer
