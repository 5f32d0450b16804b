#pragma once
// A SumoBackend without SUMO: the test sets each vehicle's speed, leader and allowed speed, and reads
// back the speeds the controller commanded. For the controller's per-step rules (free road, leader
// changes) where a real scenario would make the case hard to stage.
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "sim/backend.h"

namespace racer::sumo::test {

class FakeBackend final : public SumoBackend {
 public:
  struct Car {
    double speed = 0.0, allowed = 30.0, min_gap = 2.5, accel = 2.6, decel = 4.5;
    LeaderReading leader;
    std::string lane = "road_0";
    double signal_distance = std::numeric_limits<double>::infinity();
    char signal_state = 'G';
    std::string signal_tls = "tls";
    bool stopped = false;       // at a stop of its route
    double follow_speed = 0.0;  // the guard's speed behind its leader (0: the leader explains any bound)
    double commanded = -1.0;
    int speed_mode = 31;
  };
  std::map<std::string, Car> cars;
  double now = 0.0;

  std::string name() const override { return "fake"; }
  void start(const SumoStart&) override {}
  std::optional<int> close(std::chrono::milliseconds) noexcept override { return 0; }
  bool running() const override { return true; }
  void step() override { now += 0.1; }
  double time() override { return now; }
  int min_expected_vehicles() override { return static_cast<int>(cars.size()); }
  std::vector<std::string> vehicle_ids() override {
    std::vector<std::string> ids;
    for (const auto& [id, c] : cars) ids.push_back(id);
    return ids;
  }
  std::vector<std::string> departed_ids() override { return {}; }
  std::vector<std::string> arrived_ids() override { return {}; }
  std::vector<std::string> teleported_ids() override { return {}; }
  bool network_stuck(double min_speed) override {
    for (const auto& [id, c] : cars) {
      if (c.speed > min_speed) return false;
    }
    return !cars.empty();
  }
  std::vector<CollisionReading> collisions() override { return {}; }
  bool reports_collisions() const override { return false; }
  void set_subscriptions(bool) override {}
  double speed(const std::string& id) override { return cars.at(id).speed; }
  double odometer(const std::string&) override { return 0.0; }
  double lane_position(const std::string&) override { return 0.0; }
  std::string road_id(const std::string&) override { return "road"; }
  double min_gap(const std::string& id) override { return cars.at(id).min_gap; }
  double length(const std::string&) override { return 5.0; }
  double allowed_speed(const std::string& id) override { return cars.at(id).allowed; }
  LeaderReading leader(const std::string& id, double) override { return cars.at(id).leader; }
  std::string lane_id(const std::string& id) override { return cars.at(id).lane; }
  bool stopped(const std::string& id) override { return cars.at(id).stopped; }
  SignalReading next_signal(const std::string& id) override {
    const Car& c = cars.at(id);
    return {std::isfinite(c.signal_distance) ? c.signal_tls : std::string(), 0, c.signal_distance, c.signal_state};
  }
  double follow_speed(const std::string& id, double, double, double, const std::string&) override {
    return cars.at(id).follow_speed;
  }
  void set_speed(const std::string& id, double v) override { cars.at(id).commanded = v; }
  void set_speed_mode(const std::string& id, int mode) override { cars.at(id).speed_mode = mode; }
  std::string type_id(const std::string&) override { return "car"; }
  void set_type(const std::string&, const std::string&) override {}
  void copy_type(const std::string&, const std::string&) override {}
  std::vector<std::string> type_ids() override { return {"car"}; }
  double accel(const std::string& id) override { return cars.at(id).accel; }
  double decel(const std::string& id) override { return cars.at(id).decel; }
  std::string emission_class(const std::string&) override { return "HBEFA3/PC_G_EU4"; }
  std::string vehicle_class(const std::string&) override { return "passenger"; }
  std::string option(const std::string&) override { return ""; }
  double end_time() override { return -1.0; }
  std::vector<std::string> detector_vehicle_ids(const std::string&) override { return {}; }
};

}  // namespace racer::sumo::test
