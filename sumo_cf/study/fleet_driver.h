#pragma once
// The fleet's side of one SUMO step, for whoever steps SUMO: `racer-sumo run`'s loop
// (study/scenario_run.cpp) and a user's own TraCI loop in Python (racer.sumo.Controller,
// python/src/sumo_controller.cpp). Both call FleetDriver::after_step once after every simulation step, so
// who is driven, and how, is one implementation:
//   arrivals leave their controllers (their numbers kept), departures are taken on (by their vType,
//   or the penetration draw and the make draw), teleports are told to their controllers, every
//   fleet model's Controller drives its vehicles (one batched call per model), the traces grow.
// What it counts (DriverRecord) and driven_json, the controlled vehicles' and the driver layer's
// part of metrics.json, are the same for both.
#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

#include <nlohmann/json.hpp>

#include "control/controller.h"
#include "control/vehicle_state.h"
#include "eval/envelope.h"
#include "measure/emissions.h"
#include "measure/trace.h"
#include "models/car_following_model.h"
#include "sim/backend.h"
#include "sim/session.h"

namespace racer::sumo {

struct FleetEntry {
  std::string type;    // the vType (or vTypeDistribution) it drives, or the penetration target's name
  std::string source;  // the model file (for messages and metrics)
  std::shared_ptr<const CarFollowingModel> model;  // nullptr: SUMO's ACC drives (penetration target only)
  Envelope envelope;
  double data_step_s = 0.1;
  bool data_step_known = false;  // the model file records its data step (meta.data.dt)
  // A make of a fleet catalog (--fleet, study/fleet_catalog.h): its group id (empty: no make), car
  // and setting, and its weight in the make draw among the penetration targets (study/mixed.h).
  std::string make, car, setting;
  double weight = 1.0;
};

// Loads a model file as a fleet entry (envelope and data step from its meta).
FleetEntry load_fleet_entry(const std::string& type, const std::filesystem::path& model_file);

// A fleet entry as it drives: its Controller (nullptr: SUMO's ACC) and its departures.
struct FleetRuntime {
  FleetEntry entry;
  std::unique_ptr<Controller> controller;
  std::size_t departed = 0, arrived = 0;
};

// One vehicle of the run: who drove it, its trip and fuel, and (controlled ones) racer's numbers.
struct RunVehicle {
  std::string id, role, vtype, model;  // role: controlled | equipped | human; model: the fleet entry's source
  std::string departed_type;          // the type it departed with (before a penetration switch)
  std::string make;                   // the fleet entry's make (--fleet), else empty
  std::size_t fleet_index = static_cast<std::size_t>(-1);  // its fleet entry (-1: human)
  bool controlled = false;
  ControlledStats stats;
};

// Who is driven by whom, decided before the first step and fixed from then on.
struct DriverPlan {
  std::map<std::string, std::size_t> fleet_of_type;  // vType -> fleet index (distribution members resolved)
  // Penetration: a departing vehicle of from_type with penetration_draw(id, seed) < share is
  // switched to targets[make_draw(id, seed, target_weights)] (one target: that one).
  bool penetration = false;
  double share = -1.0;
  std::string from_type;
  std::uint64_t seed = 0;
  std::vector<std::size_t> targets;
  std::vector<double> target_weights;
  bool record_trajectories = false;  // per-step traces of the controlled vehicles
  double dt = 0.1;                   // the simulation step, s (the traces' accelerations)
};

// What the driver counted, by the step it was told of.
struct DriverRecord {
  std::size_t steps = 0;
  std::unordered_map<std::string, RunVehicle> vehicles;   // every vehicle taken on, by id
  std::unordered_map<std::string, std::size_t> fleet_of;  // fleet vehicle still driving -> fleet index
  std::unordered_map<std::string, std::size_t> trace_of;  // controlled vehicle -> index in traces
  std::vector<VehicleTrace> traces;                       // controlled vehicles, when recorded
  std::map<std::string, std::size_t> departed_by_type;
  std::size_t candidates = 0, switched = 0, departed = 0, arrived = 0;  // candidates: from_type's departures
  std::size_t teleports = 0, teleports_controlled = 0;
  double control_s = 0.0;  // wall time in the controllers (their reads, model calls and commands)
};

class FleetDriver {
 public:
  // The fleet is the caller's (it outlives the driver); its controllers are built.
  FleetDriver(DriverPlan plan, std::vector<FleetRuntime>& fleet) : plan_(std::move(plan)), fleet_(fleet) {}

  // Once after every simulation step (the first one also takes on the vehicles that were in the
  // network before it: a configuration that loads a saved state).
  void after_step(SumoBackend& api);
  // The numbers of the vehicles still driven (call once the loop has ended).
  void finish();

  const DriverPlan& plan() const { return plan_; }
  const DriverRecord& record() const { return record_; }
  DriverRecord& record() { return record_; }
  const std::vector<FleetRuntime>& fleet() const { return fleet_; }

 private:
  void take_on(SumoBackend& api, const std::string& id);
  void leave(const std::string& id);  // its controller forgets it, its numbers are kept

  DriverPlan plan_;
  std::vector<FleetRuntime>& fleet_;
  DriverRecord record_;
};

// One fleet entry in metrics.json's fleet[]: its type, model file, kind, envelope, data step,
// departures and arrivals, its make (a catalog's), and its Controller's counts (metrics_json).
// run adds what SUMO's outputs say of it (collisions, fuel, the envelope check).
nlohmann::json fleet_entry_json(const FleetRuntime& f);
// What SUMO's outputs say of each of n fleet entries, for its fleet[] record: "collisions" (those
// its vehicles were in; one between two of its own counts once) and "fuel" (its vehicles' trips,
// fuel_json's "all"). entry_of(vehicle id): its entry, >= n for a vehicle of none.
std::vector<nlohmann::json> entry_outputs_json(std::size_t n, const std::function<std::size_t(const std::string&)>& entry_of,
                                               const std::vector<CollisionEvent>& collisions,
                                               const std::vector<VehicleFuel>& fuel,
                                               const std::map<std::string, std::string>& emission_classes);
// metrics.json's "penetration" (from_type, targets, share, seed, candidates, switched,
// realised_share; target with one, the make draw with several); null without penetration.
nlohmann::json penetration_json(const FleetDriver& driver);

// metrics.json's part that the driver alone knows: the controlled vehicles (controlled_vehicles,
// controlled_steps, min_gap_m, min_ttc_s, hard_brakes, free_road_share, leader_changes), the
// driver layer summed over the fleet's controllers (model_calls, fallbacks, interventions,
// handovers, own_command_share, drivers, ...: Controller::metrics_json) and departures.
nlohmann::json driven_json(const FleetDriver& driver);

}  // namespace racer::sumo
