#pragma once
// Before a study runs: where does the scenario put the model, and has the model seen that? Each
// scenario has a few equilibrium states (the ring's uniform flow, the bottleneck's free flow and
// neck, the platoon's slowest and fastest leader speed); each is compared with the model's training
// envelope (eval/envelope.h). A model answers for states it never saw only by extrapolation, so a
// study outside it says so plainly (a warning, and metrics.json "envelope_check"), and with
// --safety sumo those vehicles are handed to SUMO's model instead.
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "eval/envelope.h"
#include "models/car_following_model.h"

namespace racer::sumo {

struct EquilibriumPoint {
  std::string what;  // "ring uniform flow", "bottleneck free flow", ...
  double v = 0.0;    // m/s (NaN: the model has no equilibrium there)
  double s = 0.0;    // m, bumper to bumper
  unsigned exits = 0;  // envelope_exits() of (s, v, v); the hand-over bounds are what matter
  bool inside() const;
};

struct EnvelopeCheck {
  Envelope envelope;
  std::vector<EquilibriumPoint> points;
  // The model is CarFollowingModel::defined_everywhere(): outside, its own law drives on the true
  // state (neither clamped nor handed over; control/controller.h). Set by the check_* below.
  bool defined_everywhere = false;
  bool inside() const;
  // One line per point outside ("ring uniform flow: v = 1.0 m/s, s = 6.8 m lies outside ... (v <
  // v_min; ...)"), saying what happens there (handover: --safety sumo); empty when all are inside.
  std::vector<std::string> problems(bool handover) const;
  nlohmann::json to_json() const;  // {"inside": bool, "envelope": {...}, "points": [...]}
};

// The ring of n vehicles of length `vehicle_length` on `circumference`: the model's equilibrium
// speed at the uniform spacing.
EnvelopeCheck check_ring(const CarFollowingModel& model, const Envelope& e, double circumference, int vehicles,
                         double vehicle_length);
// The bottleneck: free flow at the speed limit with the demand's spacing, and the neck at its
// limit with the larger of the demand's spacing and the model's equilibrium spacing there (a neck
// that cannot carry the demand queues at that state).
EnvelopeCheck check_bottleneck(const CarFollowingModel& model, const Envelope& e, double speed_limit,
                               double neck_speed_limit, double demand_veh_h, double vehicle_length);
// Roads driven at given speeds (the on-ramp motorway and its ramp at their limits; a user's
// scenario at its fastest lane's desired speed): the model's equilibrium spacing at each.
EnvelopeCheck check_speeds(const CarFollowingModel& model, const Envelope& e,
                           const std::vector<std::pair<std::string, double>>& speeds);
// The platoon: the model's equilibrium spacing at the leader's slowest and fastest speed.
EnvelopeCheck check_platoon(const CarFollowingModel& model, const Envelope& e, double leader_v_min, double leader_v_max);

}  // namespace racer::sumo
