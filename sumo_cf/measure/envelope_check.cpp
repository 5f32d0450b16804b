#include "measure/envelope_check.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <utility>

#include "measure/metrics.h"
#include "measure/string_stability.h"

namespace racer::sumo {
namespace {

EquilibriumPoint point(const Envelope& e, std::string what, double v, double s) {
  EquilibriumPoint p{std::move(what), v, s, 0};
  if (std::isfinite(v) && std::isfinite(s)) p.exits = envelope_exits(e, {s, v, v});
  return p;
}

// What a check says of the states outside depends on the model: one defined everywhere drives there itself.
EnvelopeCheck of_model(const CarFollowingModel& model, EnvelopeCheck check) {
  check.defined_everywhere = model.defined_everywhere();
  return check;
}

}  // namespace

bool EquilibriumPoint::inside() const {
  return std::isfinite(v) && std::isfinite(s) && (exits & EnvelopePolicy::kHandOverExits) == 0;
}

bool EnvelopeCheck::inside() const {
  return std::all_of(points.begin(), points.end(), [](const EquilibriumPoint& p) { return p.inside(); });
}

std::vector<std::string> EnvelopeCheck::problems(bool handover) const {
  std::vector<std::string> out;
  char buf[512];
  for (const auto& p : points) {
    if (p.inside()) continue;
    if (!std::isfinite(p.v) || !std::isfinite(p.s)) {
      std::snprintf(buf, sizeof buf, "%s: the model has no equilibrium there", p.what.c_str());
    } else {
      std::snprintf(buf, sizeof buf,
                    "%s: v = %.1f m/s, s = %.1f m lies outside the model's training envelope (%s; trained v %.1f-%.1f m/s, "
                    "s %.1f-%.1f m); %s",
                    p.what.c_str(), p.v, p.s, describe_exits(p.exits & EnvelopePolicy::kHandOverExits).c_str(),
                    envelope.v_min, envelope.v_max, envelope.s_min, envelope.s_max,
                    defined_everywhere ? "the model is defined everywhere: its own law drives there, on the true state"
                    : handover         ? "vehicles there are handed to SUMO's model"
                                       : "the model is fed clamped states there (--safety off)");
    }
    out.push_back(buf);
  }
  return out;
}

nlohmann::json EnvelopeCheck::to_json() const {
  nlohmann::json pts = nlohmann::json::array();
  for (const auto& p : points) {
    pts.push_back({{"what", p.what},
                   {"speed_mps", number_or_null(p.v)},
                   {"spacing_m", number_or_null(p.s)},
                   {"inside", p.inside()},
                   {"outside", describe_exits(p.exits)}});
  }
  return {{"inside", inside()}, {"envelope", envelope.to_json()}, {"points", pts}};
}

EnvelopeCheck check_ring(const CarFollowingModel& model, const Envelope& e, double circumference, int vehicles,
                         double vehicle_length) {
  const double s = circumference / vehicles - vehicle_length;
  return of_model(model, {e, {point(e, "ring uniform flow", equilibrium_speed(model, s), s)}});
}

EnvelopeCheck check_bottleneck(const CarFollowingModel& model, const Envelope& e, double speed_limit,
                               double neck_speed_limit, double demand_veh_h, double vehicle_length) {
  const auto demand_spacing = [&](double v) { return 3600.0 * v / demand_veh_h - vehicle_length; };
  const double s_neck_model = equilibrium_spacing(model, neck_speed_limit);
  const double s_demand = demand_spacing(neck_speed_limit);
  const double s_neck = std::isfinite(s_neck_model) ? std::max(s_demand, s_neck_model) : s_neck_model;
  // Saturated: the demand fills the neck, whose cars follow at the model's equilibrium spacing (and
  // queue upstream when it is longer than the demand's); otherwise they drive at the limit with slack.
  const std::string neck = !std::isfinite(s_neck_model) ? "bottleneck neck"
                           : s_neck_model >= s_demand  ? "bottleneck neck (saturated)"
                                                       : "bottleneck neck (not saturated)";
  return of_model(model, {e, {point(e, "bottleneck free flow", speed_limit, demand_spacing(speed_limit)),
                              point(e, neck, neck_speed_limit, s_neck)}});
}

EnvelopeCheck check_speeds(const CarFollowingModel& model, const Envelope& e,
                           const std::vector<std::pair<std::string, double>>& speeds) {
  EnvelopeCheck check{e, {}};
  for (const auto& [what, v] : speeds) check.points.push_back(point(e, what, v, equilibrium_spacing(model, v)));
  return of_model(model, std::move(check));
}

EnvelopeCheck check_platoon(const CarFollowingModel& model, const Envelope& e, double leader_v_min, double leader_v_max) {
  return of_model(model, {e,
                          {point(e, "platoon at the leader's slowest speed", leader_v_min, equilibrium_spacing(model, leader_v_min)),
                           point(e, "platoon at the leader's fastest speed", leader_v_max, equilibrium_spacing(model, leader_v_max))}});
}

}  // namespace racer::sumo
