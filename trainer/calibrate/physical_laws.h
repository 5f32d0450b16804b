#pragma once
// What calibration needs to know about each physical model, beside its law (models/*.h): the
// calibrated parameters in a fixed order, their bounds, the starting points for multi-start, the
// law evaluated on a raw parameter vector (any scalar, for Ceres Jets) and how to build the
// CarFollowingModel from a solution. One struct per model; the solver code is generic.
#include <array>
#include <memory>
#include <vector>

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

}  // namespace racer
