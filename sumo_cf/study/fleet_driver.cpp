#include "study/fleet_driver.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <set>

#include "common/error.h"
#include "measure/metrics.h"
#include "runtime/model_file.h"
#include "study/mixed.h"

namespace racer::sumo {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
double finite_or_nan(double x) { return std::isfinite(x) ? x : kNaN; }

}  // namespace

FleetEntry load_fleet_entry(const std::string& type, const std::filesystem::path& model_file) {
  LoadedModel loaded = load_model(model_file);
  FleetEntry e;
  e.type = type;
  e.source = model_file.string();
  e.model = std::shared_ptr<const CarFollowingModel>(std::move(loaded.model));
  e.envelope = Envelope::from_meta(loaded.meta, model_file.string());
  const auto& meta = loaded.meta;
  if (meta.is_object() && meta.contains("data") && meta["data"].is_object() && meta["data"].contains("dt") &&
      meta["data"]["dt"].is_number()) {
    e.data_step_s = meta["data"]["dt"].get<double>();
    e.data_step_known = true;
    if (!(e.data_step_s > 0.0)) throw InputError(model_file.string(), 0, "meta.data.dt", "the data step must be > 0 s");
  }
  return e;
}

void FleetDriver::leave(const std::string& id) {
  const auto it = record_.fleet_of.find(id);
  if (it == record_.fleet_of.end()) return;
  FleetRuntime& f = fleet_[it->second];
  if (f.controller && f.controller->has(id)) {
    record_.vehicles[id].stats = f.controller->vehicle(id).stats;
    f.controller->remove(id);
  }
}

// A departing vehicle: by its type (or the penetration draw) driven by a fleet entry, or human.
void FleetDriver::take_on(SumoBackend& api, const std::string& id) {
  ++record_.departed;
  RunVehicle v;
  v.id = id;
  v.departed_type = api.type_id(id);
  v.vtype = v.departed_type;
  ++record_.departed_by_type[v.departed_type];
  std::size_t fi = fleet_.size();
  if (const auto d = plan_.fleet_of_type.find(v.departed_type); d != plan_.fleet_of_type.end()) {
    fi = d->second;
  } else if (plan_.penetration && v.departed_type == plan_.from_type) {
    ++record_.candidates;
    if (penetration_draw(id, plan_.seed) < plan_.share) {
      // The make is a second draw of the id alone (mixed.h): the same car at every share.
      fi = plan_.targets[plan_.targets.size() == 1 ? 0 : make_draw(id, plan_.seed, plan_.target_weights)];
      api.set_type(id, fleet_[fi].entry.type);
      v.vtype = fleet_[fi].entry.type;
      ++record_.switched;
    }
  }
  if (fi < fleet_.size()) {
    FleetRuntime& f = fleet_[fi];
    ++f.departed;
    v.model = f.entry.source.empty() ? "sumo:ACC" : f.entry.source;
    v.make = f.entry.make;
    v.fleet_index = fi;
    if (f.controller) {
      v.role = "controlled";
      v.controlled = true;
      f.controller->add(api, id, Mode::kControlled);
    } else {
      v.role = "equipped";
    }
    record_.fleet_of[id] = fi;
    if (plan_.record_trajectories && v.controlled) {
      record_.trace_of[id] = record_.traces.size();
      record_.traces.push_back({});
      record_.traces.back().id = id;
      record_.traces.back().role = v.role;
    }
  } else {
    v.role = "human";
  }
  record_.vehicles.emplace(id, std::move(v));
}

void FleetDriver::after_step(SumoBackend& api) {
  ++record_.steps;
  const double t = api.time();
  for (const auto& id : api.arrived_ids()) {
    ++record_.arrived;
    const auto it = record_.fleet_of.find(id);
    if (it != record_.fleet_of.end()) {
      ++fleet_[it->second].arrived;
      leave(id);
      record_.fleet_of.erase(it);
    }
  }
  std::vector<std::string> new_ids = api.departed_ids();
  if (record_.steps == 1) {
    // Vehicles already in the network at the start (a configuration that loads a saved state)
    // never depart: they are taken on at the first step like the ones that do.
    std::set<std::string> now(new_ids.begin(), new_ids.end());
    for (const auto& id : api.vehicle_ids()) {
      if (!now.count(id)) new_ids.push_back(id);
    }
  }
  for (const auto& id : new_ids) take_on(api, id);
  // (Before the controllers read: a teleported car moved without driving, e.g. past a red light.)
  for (const auto& id : api.teleported_ids()) {
    ++record_.teleports;
    const auto it = record_.fleet_of.find(id);
    if (it == record_.fleet_of.end() || !fleet_[it->second].controller) continue;
    ++record_.teleports_controlled;
    fleet_[it->second].controller->teleported(id);
  }
  const auto c0 = std::chrono::steady_clock::now();
  for (auto& f : fleet_) {
    if (f.controller) f.controller->step(api);
  }
  record_.control_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - c0).count();
  if (!plan_.record_trajectories) return;
  for (auto& f : fleet_) {
    if (!f.controller) continue;
    for (const auto& cv : f.controller->vehicles()) {
      auto& tr = record_.traces[record_.trace_of[cv.id]];
      tr.push(t, api.odometer(cv.id), cv.state.v, plan_.dt, cv.has_leader ? cv.state.s : kNaN, cv.has_leader ? cv.state.vl : kNaN,
              cv.mode == Mode::kControlled ? 1 : cv.mode == Mode::kReleased ? 2 : 0);
    }
  }
}

void FleetDriver::finish() {
  for (auto& f : fleet_) {
    if (!f.controller) continue;
    for (const auto& cv : f.controller->vehicles()) record_.vehicles[cv.id].stats = cv.stats;
  }
}

nlohmann::json fleet_entry_json(const FleetRuntime& f) {
  nlohmann::json e{{"type", f.entry.type}, {"model", f.entry.model ? f.entry.source : "sumo:ACC"},
                   {"kind", f.entry.model ? f.entry.model->kind() : "sumo-acc"},
                   {"envelope", f.entry.envelope.to_json()}, {"data_step_s", f.entry.data_step_s},
                   {"departed", f.departed}, {"arrived", f.arrived}};
  if (!f.entry.make.empty()) {
    e["make"] = f.entry.make;
    e["car"] = f.entry.car;
    e["setting"] = f.entry.setting;
    e["weight"] = f.entry.weight;
  }
  if (f.controller) e.update(f.controller->metrics_json());
  return e;
}

std::vector<nlohmann::json> entry_outputs_json(std::size_t n, const std::function<std::size_t(const std::string&)>& entry_of,
                                               const std::vector<CollisionEvent>& collisions,
                                               const std::vector<VehicleFuel>& fuel,
                                               const std::map<std::string, std::string>& emission_classes) {
  std::vector<std::size_t> crashes(n, 0);
  for (const auto& c : collisions) {
    const std::size_t a = entry_of(c.collider), b = entry_of(c.victim);
    if (a < n) ++crashes[a];
    if (b < n && b != a) ++crashes[b];
  }
  std::vector<std::vector<VehicleFuel>> entry_fuel(n);
  for (const auto& f : fuel) {
    if (const std::size_t i = entry_of(f.id); i < n) entry_fuel[i].push_back(f);
  }
  std::vector<nlohmann::json> out(n);
  for (std::size_t i = 0; i < n; ++i) {
    out[i] = {{"collisions", crashes[i]}, {"fuel", fuel_json(entry_fuel[i], emission_classes)["by_role"]["all"]}};
  }
  return out;
}

nlohmann::json penetration_json(const FleetDriver& driver) {
  const DriverPlan& plan = driver.plan();
  if (!plan.penetration) return nullptr;
  const DriverRecord& r = driver.record();
  nlohmann::json targets = nlohmann::json::array();
  for (const std::size_t i : plan.targets) targets.push_back(driver.fleet()[i].entry.type);
  nlohmann::json p{{"from_type", plan.from_type}, {"targets", targets}, {"share", plan.share}, {"seed", plan.seed},
                   {"candidates", r.candidates}, {"switched", r.switched},
                   {"realised_share", number_or_null(r.candidates ? static_cast<double>(r.switched) / static_cast<double>(r.candidates)
                                                                  : kNaN)}};
  if (plan.targets.size() == 1) p["target"] = targets[0];
  // Which draw picked each equipped vehicle's make (fleet[i]["make"] and its counts).
  if (plan.targets.size() > 1) p["make_draw"] = "make_draw(id, seed, weights), independent of the share";
  return p;
}

nlohmann::json driven_json(const FleetDriver& driver) {
  const DriverRecord& r = driver.record();
  nlohmann::json m;
  m["steps"] = r.steps;
  m["departed"] = r.departed;
  m["arrived"] = r.arrived;
  m["departed_by_type"] = r.departed_by_type;
  m["teleports"] = r.teleports;
  m["teleports_controlled"] = r.teleports_controlled;
  m["controller_wall_s"] = r.control_s;
  ControlledStats total;
  std::size_t controlled = 0, hard = 0, steps = 0, free_steps = 0, changes = 0;
  for (const auto& [id, v] : r.vehicles) {
    if (!v.controlled) continue;
    ++controlled;
    hard += v.stats.hard_brakes;
    steps += v.stats.steps;
    free_steps += v.stats.free_road_steps;
    changes += v.stats.leader_changes;
    total.min_gap_m = std::min(total.min_gap_m, v.stats.min_gap_m);
    total.min_ttc_s = std::min(total.min_ttc_s, v.stats.min_ttc_s);
  }
  m["controlled_vehicles"] = controlled;
  m["controlled_steps"] = steps;
  m["min_gap_m"] = number_or_null(finite_or_nan(total.min_gap_m));
  m["min_ttc_s"] = number_or_null(finite_or_nan(total.min_ttc_s));
  m["hard_brakes"] = hard;
  m["hard_brake_threshold_mps2"] = kHardBrakeMps2;
  m["free_road_share"] = number_or_null(steps ? static_cast<double>(free_steps) / static_cast<double>(steps) : kNaN);
  m["leader_changes"] = changes;
  // The driver layer and the model calls over every controlled vehicle-step of the whole fleet.
  std::vector<const Controller*> controllers;
  for (const auto& f : driver.fleet()) {
    if (f.controller) controllers.push_back(f.controller.get());
  }
  const nlohmann::json all = Controller::metrics_json(controllers);
  for (const char* key : {"model_calls", "fallbacks", "responsible_vehicle_steps", "interventions",
                          "safety_interventions", "handovers", "handover_share", "envelope_clamped_fraction", "signal_stops",
                          "red_light_violations", "scheduled_stops", "own_command_share", "drivers"}) {
    m[key] = all[key];
  }
  return m;
}

}  // namespace racer::sumo
