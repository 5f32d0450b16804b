#pragma once
// Who drives the cars racer drives on its own ring and bottleneck roads: one model (one
// Controller), or a fleet of car makes (sweep --fleet, study/fleet_catalog.h), one Controller per
// make with its own model and envelope. With a fleet, an equipped vehicle is driven by the make
// make_draw(id, seed, weights) picks (study/mixed.h): racer-sumo run's draw, so a car keeps its
// make at every penetration level and the makes' shares follow their weights.
#include <cstdint>
#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

#include <nlohmann/json.hpp>

#include "control/controller.h"
#include "measure/emissions.h"
#include "sim/session.h"
#include "study/fleet_driver.h"

namespace racer::sumo {

class RoadDrivers {
 public:
  // InputError unless the road is driven by at most one of a model and a fleet, and every make
  // has a model (a study calls it first, before it checks envelopes or starts SUMO).
  static void check(const CarFollowingModel* model, const std::vector<FleetEntry>& fleet);
  // model (not owned; outlives the drivers) or fleet, not both; neither: nobody is driven (any()
  // is false). base: the study's controller options (its envelope is replaced by each make's).
  RoadDrivers(const CarFollowingModel* model, const std::vector<FleetEntry>& fleet, const ControllerOptions& base,
              std::uint64_t seed);

  bool any() const { return !controllers_.empty(); }
  bool is_fleet() const { return !fleet_.empty(); }
  // The controller that drives `id` from now on (its make's, drawn once per id); the caller adds it.
  Controller& take(const std::string& id);
  // The controller driving `id`, nullptr for a vehicle none drives.
  Controller* of(const std::string& id) const;
  void remove(const std::string& id);  // it arrived: its controller forgets it
  void step(SumoBackend& api);         // every controller, once per simulation step

  // The driver layer over every controller (Controller::metrics_json). With a fleet also
  // "fleet": per make its group, car, setting, weight, model, kind, envelope, departures, its
  // controller's counts, the collisions its cars were in and their fuel (as run's metrics.json
  // fleet[], which the sweep's makes.csv reads).
  nlohmann::json metrics_json(const std::vector<CollisionEvent>& collisions, const std::vector<VehicleFuel>& fuel,
                              const Session& session) const;

 private:
  std::vector<FleetEntry> fleet_;
  std::vector<double> weights_;
  std::uint64_t seed_ = 0;
  std::vector<std::unique_ptr<Controller>> controllers_;  // one, or one per make (fleet_'s order)
  std::vector<std::size_t> departed_;                     // vehicles taken per controller
  std::unordered_map<std::string, std::size_t> owner_;    // vehicle -> its controller, for good
};

}  // namespace racer::sumo
