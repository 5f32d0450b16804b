#pragma once
// What calibration needs to know about each physical model, beside its law (models/*.h): the
// calibrated parameters in a fixed order, their bounds, the starting points for multi-start, the
// law evaluated on a raw parameter vector (any scalar, for Ceres Jets) and how to build the
// CarFollowingModel from a solution. One struct per model; the solver code is generic.
#include <array>
#include <limits>
#include <memory>
#include <vector>

#include "models/acc.h"
#include "models/gipps.h"
#include "models/idm.h"
#include "models/ovrv.h"

namespace racer {

struct OvrvLaw {
  static constexpr int kParams = 4;
  static constexpr const char* kKind = "ovrv";
  static constexpr std::array<const char*, kParams> kNames{"k1", "k2", "eta", "tau"};
  // The SciPy yardstick's bounds (issue 2): gains in [0, 2], standstill gap [0, 60] m, time gap [0, 5] s.
  static constexpr std::array<double, kParams> kLower{0.0, 0.0, 0.0, 0.0};
  static constexpr std::array<double, kParams> kUpper{2.0, 2.0, 60.0, 5.0};
  // First: the reference's x0 (racer_ref.py); then points spread over the plausible ACC range
  // (short and long time gaps, weak and strong gains), so a trajectory fit that a bad basin would
  // trap from x0 has other ways in.
  static std::vector<std::array<double, kParams>> starts() {
    return {{0.1, 0.3, 5.0, 1.5}, {0.05, 0.1, 2.0, 1.0}, {0.3, 0.6, 10.0, 2.0}, {0.02, 0.5, 15.0, 0.8},
            {0.15, 0.2, 3.0, 2.5}};
  }
  template <class T>
  static T accel(const T* p, const T& s, const T& v, const T& vl) {
    return ovrv_acceleration(p[0], p[1], p[2], p[3], s, v, vl - v);
  }
  static std::unique_ptr<CarFollowingModel> make(const double* p) {
    return std::make_unique<OvrvModel>(OvrvParams{p[0], p[1], p[2], p[3]});
  }
};

struct IdmLaw {
  static constexpr int kParams = 5;  // delta stays 4, the usual choice
  static constexpr const char* kKind = "idm";
  static constexpr std::array<const char*, kParams> kNames{"v0", "T", "s0", "a", "b"};
  // v0 up to 70 m/s: in car following v0 is barely identified and must not hit a bound that
  // distorts the others; a and b > 0 keep sqrt(ab) defined.
  static constexpr std::array<double, kParams> kLower{1.0, 0.1, 0.0, 0.1, 0.1};
  static constexpr std::array<double, kParams> kUpper{70.0, 5.0, 30.0, 5.0, 10.0};
  static std::vector<std::array<double, kParams>> starts() {
    return {{33.3, 1.5, 2.0, 1.0, 1.5}, {25.0, 1.0, 5.0, 0.7, 2.0}, {40.0, 2.0, 10.0, 1.5, 3.0},
            {30.0, 0.8, 3.0, 2.0, 1.0}};
  }
  template <class T>
  static T accel(const T* p, const T& s, const T& v, const T& vl) {
    return idm_acceleration(p[0], p[1], p[2], p[3], p[4], 4.0, s, v, vl - v);
  }
  static std::unique_ptr<CarFollowingModel> make(const double* p) {
    return std::make_unique<IdmModel>(IdmParams{p[0], p[1], p[2], p[3], p[4], 4.0});
  }
};

struct GippsLaw {
  static constexpr int kParams = 6;
  static constexpr const char* kKind = "gipps";
  static constexpr std::array<const char*, kParams> kNames{"a", "b", "b_hat", "v0", "tau", "s0"};
  // tau >= 0.1 s: it divides the acceleration; brakings from gentle to emergency.
  static constexpr std::array<double, kParams> kLower{0.1, 0.5, 0.5, 1.0, 0.1, 0.0};
  static constexpr std::array<double, kParams> kUpper{5.0, 10.0, 10.0, 70.0, 5.0, 30.0};
  static std::vector<std::array<double, kParams>> starts() {
    return {{1.5, 3.0, 3.0, 33.3, 0.8, 3.0}, {1.0, 2.0, 2.5, 25.0, 1.2, 5.0}, {2.0, 4.0, 3.5, 40.0, 0.5, 2.0},
            {0.8, 1.5, 1.5, 30.0, 1.5, 8.0}};
  }
  template <class T>
  static T accel(const T* p, const T& s, const T& v, const T& vl) {
    return gipps_acceleration(p[0], p[1], p[2], p[3], p[4], p[5], s, v, vl);
  }
  static std::unique_ptr<CarFollowingModel> make(const double* p) {
    return std::make_unique<GippsModel>(GippsParams{p[0], p[1], p[2], p[3], p[4], p[5]});
  }
};

// The ACC law (models/acc.h). Its bounds are the car's own: calibrate.cpp's acc_param_box() derives
// them from the data (kDataBounds), so the fit is a plausible ACC by construction:
//   T       in the range of the time gaps the data's steady states show: [max(0.5, 0.75 p10), p90]
//           of s / v over rows with v > 5 m/s, |r| < 0.3 m/s and |a| < 0.2 m/s^2 ([0.6, 3] s when
//           fewer than 50 such rows; s / v = s0 / v + T overstates T, hence the 0.75); so tau = 0,
//           OVRV's usual fit on OpenACC runs, cannot come out;
//   s0      the standstill gaps the data shows, [0.8 p10, 1.2 p90] of s over rows where both cars
//           stand (at least 20 of them), else [1, 8] m (those of commercial ACCs);
//   k_s     [0.02, 1] 1/s^2 and k_v [0.05, 1.5] 1/s: positive, so the gap is controlled at all;
//   k_ca_s  [0.1, 1.5] and k_ca_v [0.1, 1.5]: the collision-avoidance gains on top, positive: an
//           ACC has that mode, and a fit without it (both at 0 on AstaZero car 2's p7 run, which has
//           no hard stop) crashed into the leader's stop on its held-out p8 run (docs/results.md);
//   v_set   [highest speed in the data, that + 5] m/s, starting at the highest speed: a car seen
//           at that speed was set to at least it, and where the data never shows it cruising the
//           set speed is not identified, so it stays at that lowest value the data allows (an
//           invented margin above it let ten copies outrun their lead by up to 61 %,
//           docs/results.md); the road's limit is the driver's choice in SUMO (--set-speed road);
//   fixed   k_set = 0.4 1/s (SUMO's ACC speed-control gain: car following does not identify it),
//           a_max = p99.9 of the target acceleration in [1, 3.5] m/s^2 and b_max = the hardest
//           braking seen (p0.1) but at least 6 m/s^2 (the collision-avoidance capability), at most 9.
// A start's NaN stands for the box's own default (from the data) of that coordinate.
struct AccLaw {
  static constexpr int kParams = 10;
  static constexpr const char* kKind = "acc";
  static constexpr bool kDataBounds = true;
  static constexpr std::array<const char*, kParams> kNames{"T",     "s0",    "k_s",   "k_v",   "k_ca_s",
                                                           "k_ca_v", "v_set", "k_set", "a_max", "b_max"};
  static std::vector<std::array<double, kParams>> starts() {
    constexpr double d = std::numeric_limits<double>::quiet_NaN();
    return {{d, 3.0, 0.1, 0.3, 0.2, 0.3, d, d, d, d},
            {d, 2.0, 0.05, 0.2, 0.5, 0.5, d, d, d, d},
            {d, 5.0, 0.25, 0.6, 0.1, 0.1, d, d, d, d},
            {d, 1.5, 0.03, 0.1, 0.3, 0.8, d, d, d, d}};
  }
  template <class T>
  static T accel(const T* p, const T& s, const T& v, const T& vl) {
    return acc_acceleration(p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], p[9], s, v, vl - v);
  }
  static AccParams params(const double* p) { return {p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], p[9]}; }
  static std::unique_ptr<CarFollowingModel> make(const double* p) { return std::make_unique<AccModel>(params(p)); }
};

}  // namespace racer
