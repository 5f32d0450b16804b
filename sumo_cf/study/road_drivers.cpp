#include "study/road_drivers.h"

#include "common/error.h"
#include "measure/metrics.h"
#include "study/mixed.h"

namespace racer::sumo {

void RoadDrivers::check(const CarFollowingModel* model, const std::vector<FleetEntry>& fleet) {
  if (model && !fleet.empty()) throw InputError("a road is driven by one model or by a fleet of makes, not both");
  for (const FleetEntry& e : fleet) {
    if (!e.model) throw InputError("the fleet's make '" + e.make + "' has no model (SUMO's ACC drives only a user's scenario's makes)");
  }
}

RoadDrivers::RoadDrivers(const CarFollowingModel* model, const std::vector<FleetEntry>& fleet, const ControllerOptions& base,
                         std::uint64_t seed)
    : fleet_(fleet), seed_(seed) {
  check(model, fleet);
  if (model) {
    controllers_.push_back(std::make_unique<Controller>(*model, base));
  }
  for (const FleetEntry& e : fleet_) {
    ControllerOptions co = base;
    co.envelope = e.envelope;
    controllers_.push_back(std::make_unique<Controller>(*e.model, co));
    weights_.push_back(e.weight);
  }
  if (!weights_.empty()) check_make_weights(weights_);
  departed_.assign(controllers_.size(), 0);
}

Controller& RoadDrivers::take(const std::string& id) {
  if (!any()) throw std::logic_error("RoadDrivers::take: nobody drives on this road");
  const std::size_t i = fleet_.empty() || controllers_.size() == 1 ? 0 : make_draw(id, seed_, weights_);
  owner_[id] = i;
  ++departed_[i];
  return *controllers_[i];
}

Controller* RoadDrivers::of(const std::string& id) const {
  const auto it = owner_.find(id);
  if (it == owner_.end()) return nullptr;
  Controller* c = controllers_[it->second].get();
  return c->has(id) ? c : nullptr;
}

void RoadDrivers::remove(const std::string& id) {
  if (Controller* c = of(id)) c->remove(id);
}

void RoadDrivers::step(SumoBackend& api) {
  for (auto& c : controllers_) c->step(api);
}

nlohmann::json RoadDrivers::metrics_json(const std::vector<CollisionEvent>& collisions, const std::vector<VehicleFuel>& fuel,
                                         const Session& session) const {
  std::vector<const Controller*> all;
  for (const auto& c : controllers_) all.push_back(c.get());
  nlohmann::json m = controllers_.size() == 1 && fleet_.empty() ? controllers_[0]->metrics_json() : Controller::metrics_json(all);
  if (fleet_.empty()) return m;
  const auto make_of = [&](const std::string& id) {
    const auto it = owner_.find(id);
    return it == owner_.end() ? fleet_.size() : it->second;
  };
  const auto outputs = entry_outputs_json(fleet_.size(), make_of, collisions, fuel, session.emission_classes());
  nlohmann::json makes = nlohmann::json::array();
  for (std::size_t i = 0; i < fleet_.size(); ++i) {
    // The same record as run's fleet[] (fleet_driver.h), plus what SUMO's outputs say of the make.
    FleetRuntime view;
    view.entry = fleet_[i];
    view.departed = departed_[i];
    nlohmann::json e = fleet_entry_json(view);
    e.erase("arrived");  // (the roads do not count arrivals per vehicle)
    e.update(controllers_[i]->metrics_json());
    e.update(outputs[i]);
    makes.push_back(std::move(e));
  }
  m["fleet"] = std::move(makes);
  return m;
}

}  // namespace racer::sumo
