#pragma once
// Analytic (linear) string stability of a car-following law a = f(s, v, dv), dv = vl - v, at
// equilibrium (vl = v, a = 0): with the partial derivatives f_s, f_v (at constant dv) and f_dv,
//   lambda2 = f_s / f_v^3 * (f_v^2 / 2 - f_dv * f_v - f_s)        (Gunter et al.)
// and the platoon is string stable at that speed when lambda2 <= 0 (for OVRV this is exactly
// k2 tau + k1 tau^2 / 2 >= 1). Any CarFollowingModel works: the derivatives are central
// differences of its acceleration() with the whole history window held at the state (the
// steady-state response, which is what the equilibrium analysis linearises). An ACC law's set
// speed is taken not to bind (CfState::set_speed = +inf): the analysis is of following.
#include <vector>

#include "models/car_following_model.h"

namespace racer::sumo {

struct StringStabilityPoint {
  double v = 0.0;       // equilibrium speed, m/s
  double s = 0.0;       // equilibrium spacing, m (NaN: no spacing in range gives a = 0)
  double f_s = 0.0, f_v = 0.0, f_dv = 0.0;
  double lambda2 = 0.0;  // NaN where undefined (no equilibrium, or f_v = 0)
  bool stable() const { return lambda2 <= 0.0; }  // false for NaN
};

struct StringStabilityOptions {
  double s_lo = 0.5, s_hi = 300.0;  // bisection bracket for the equilibrium spacing, m
  double h_s = 0.05, h_v = 0.02;    // central-difference steps, m and m/s
};

// a(s, v, vl) with a constant history window.
double steady_acceleration(const CarFollowingModel& model, double s, double v, double vl);

// Equilibrium spacing at speed v: bisection on a(s, v, v) = 0 over the bracket (NaN when the
// acceleration does not change sign there).
double equilibrium_spacing(const CarFollowingModel& model, double v, const StringStabilityOptions& o = {});

// Equilibrium speed at spacing s: bisection on a(s, v, v) = 0 over v in [0, v_hi] (NaN when the
// acceleration does not change sign there; 0 when the model brakes even at standstill).
double equilibrium_speed(const CarFollowingModel& model, double s, double v_hi = 45.0);

StringStabilityPoint string_stability_at(const CarFollowingModel& model, double v, const StringStabilityOptions& o = {});
std::vector<StringStabilityPoint> string_stability(const CarFollowingModel& model, const std::vector<double>& speeds,
                                                   const StringStabilityOptions& o = {});

}  // namespace racer::sumo
