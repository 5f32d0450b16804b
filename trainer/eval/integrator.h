#pragma once
// The closed-loop step: the one place where a model's acceleration becomes motion. The offline
// evaluator, the trajectory calibration (through Ceres Jets, hence the template) and the SUMO
// controller all call this, so their trajectories agree step for step.
#include <string>

namespace racer {

enum class Integrator {
  // The paper's explicit Euler (and the PyTorch reference's): spacing moves with the old speeds,
  //   v' = max(0, v + a dt),  s' = s + (vl - v) dt.
  kPaperEuler,
  // SUMO's default Euler update: positions move with the new speeds of both vehicles,
  //   v' = max(0, v + a dt),  s' = s + (vl' - v') dt.
  kSumoEuler,
};

Integrator parse_integrator(const std::string& name);  // "paper" | "sumo"; throws InputError
std::string to_string(Integrator integrator);

// Advances the follower (s, v) by one step dt given the acceleration a chosen at the current state,
// the leader's speed now (vl) and at the end of the step (vl_next). clamp_v keeps v' >= 0 (vehicles
// do not reverse); it is on everywhere except where a caller explicitly studies the raw law.
template <class T>
inline void integrate_step(Integrator method, double dt, const T& a, const T& vl, const T& vl_next, T& s,
                           T& v, bool clamp_v = true) {
  T v_next = v + a * dt;
  if (clamp_v && v_next < T(0.0)) v_next = T(0.0);
  if (method == Integrator::kPaperEuler) {
    s = s + (vl - v) * dt;
  } else {
    s = s + (vl_next - v_next) * dt;
  }
  v = v_next;
}

}  // namespace racer
