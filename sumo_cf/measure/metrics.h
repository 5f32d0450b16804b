#pragma once
// The numbers a study reports (written as JSON): safety (collisions, minimum gap, minimum
// time-to-collision), string stability (per-link disturbance amplification), throughput at a
// detector, and, for replays of real platoons, the error against the real followers.
#include <set>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "measure/trace.h"
#include "sim/session.h"

namespace racer::sumo {

struct SafetyMetrics {
  std::size_t collisions = 0;
  double min_gap_m = 0.0;    // over every recorded vehicle with a leader (NaN if none)
  double min_ttc_s = 0.0;    // s / (v - vl) over steps where the follower closes in (inf if never)
};
SafetyMetrics safety_metrics(const std::vector<VehicleTrace>& traces, const std::vector<CollisionEvent>& collisions,
                             double from_s);

// For a platoon (traces in order, leader first): link i compares vehicle i+1 with vehicle i. The
// amplification is the ratio of the speed standard deviations after `from_s` (the l2 string
// stability measure; > 1 means the disturbance grows down the platoon), also as peak-to-peak ratio.
nlohmann::json amplification_json(const std::vector<VehicleTrace>& platoon, double from_s);

// Counts each vehicle once, when it is first seen on the detector, with its speed then.
class DetectorCounter {
 public:
  explicit DetectorCounter(std::string id = "") : id_(std::move(id)) {}
  void observe(SumoBackend& api, double time_s, double from_s);
  nlohmann::json to_json(double observed_s) const;  // vehicles, flow_veh_per_h, mean_speed_mps
  std::size_t count() const { return seen_.size(); }

 private:
  std::string id_;
  std::set<std::string> seen_;
  double speed_sum_ = 0.0;
  std::size_t counted_ = 0;
};

nlohmann::json collisions_json(const std::vector<CollisionEvent>& collisions);

// JSON number or null for NaN/inf (JSON has no NaN).
nlohmann::json number_or_null(double x);

}  // namespace racer::sumo
