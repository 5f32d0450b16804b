#include "measure/metrics.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace racer::sumo {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

struct Spread {
  double std = kNaN, range = kNaN;
};

Spread speed_spread(const VehicleTrace& tr, double from_s) {
  double sum = 0.0, sum2 = 0.0, lo = std::numeric_limits<double>::infinity(), hi = -lo;
  std::size_t n = 0;
  for (std::size_t k = 0; k < tr.t.size(); ++k) {
    if (tr.t[k] < from_s) continue;
    sum += tr.v[k];
    sum2 += tr.v[k] * tr.v[k];
    lo = std::min(lo, tr.v[k]);
    hi = std::max(hi, tr.v[k]);
    ++n;
  }
  Spread out;
  if (n < 2) return out;
  const double mean = sum / static_cast<double>(n);
  out.std = std::sqrt(std::max(0.0, sum2 / static_cast<double>(n) - mean * mean));
  out.range = hi - lo;
  return out;
}

double ratio(double num, double den) { return den > 1e-9 ? num / den : kNaN; }

}  // namespace

nlohmann::json number_or_null(double x) { return std::isfinite(x) ? nlohmann::json(x) : nlohmann::json(nullptr); }

SafetyMetrics safety_metrics(const std::vector<VehicleTrace>& traces, const std::vector<CollisionEvent>& collisions,
                             double from_s) {
  SafetyMetrics m;
  m.collisions = collisions.size();
  m.min_gap_m = std::numeric_limits<double>::infinity();
  m.min_ttc_s = std::numeric_limits<double>::infinity();
  for (const auto& tr : traces) {
    for (std::size_t k = 0; k < tr.t.size(); ++k) {
      if (tr.t[k] < from_s || !std::isfinite(tr.s[k])) continue;
      m.min_gap_m = std::min(m.min_gap_m, tr.s[k]);
      const double closing = tr.v[k] - tr.vl[k];
      if (closing > 1e-9) m.min_ttc_s = std::min(m.min_ttc_s, std::max(0.0, tr.s[k]) / closing);
    }
  }
  if (!std::isfinite(m.min_gap_m)) m.min_gap_m = kNaN;
  return m;
}

nlohmann::json amplification_json(const std::vector<VehicleTrace>& platoon, double from_s) {
  nlohmann::json links = nlohmann::json::array();
  std::vector<Spread> spreads;
  for (const auto& tr : platoon) spreads.push_back(speed_spread(tr, from_s));
  double worst = kNaN;
  for (std::size_t i = 0; i + 1 < platoon.size(); ++i) {
    const double r = ratio(spreads[i + 1].std, spreads[i].std);
    if (std::isfinite(r)) worst = std::isfinite(worst) ? std::max(worst, r) : r;
    links.push_back({{"leader", platoon[i].id},
                     {"follower", platoon[i + 1].id},
                     {"speed_std_leader_mps", number_or_null(spreads[i].std)},
                     {"speed_std_follower_mps", number_or_null(spreads[i + 1].std)},
                     {"speed_std_ratio", number_or_null(r)},
                     {"speed_range_ratio", number_or_null(ratio(spreads[i + 1].range, spreads[i].range))}});
  }
  double total = platoon.size() >= 2 ? ratio(spreads.back().std, spreads.front().std) : kNaN;
  return {{"from_s", from_s},
          {"links", links},
          {"max_link_speed_std_ratio", number_or_null(worst)},
          {"last_over_first_speed_std_ratio", number_or_null(total)}};
}

void DetectorCounter::observe(SumoBackend& api, double time_s, double from_s) {
  if (id_.empty()) return;
  for (const auto& id : api.detector_vehicle_ids(id_)) {
    if (!seen_.insert(id).second) continue;
    if (time_s < from_s) continue;  // seen (so not counted later) but in the warm-up
    speed_sum_ += api.speed(id);
    ++counted_;
  }
}

nlohmann::json DetectorCounter::to_json(double observed_s) const {
  return {{"id", id_},
          {"vehicles", counted_},
          {"observed_s", observed_s},
          {"flow_veh_per_h", number_or_null(observed_s > 0 ? 3600.0 * static_cast<double>(counted_) / observed_s : kNaN)},
          {"mean_speed_mps", number_or_null(counted_ ? speed_sum_ / static_cast<double>(counted_) : kNaN)}};
}

nlohmann::json collisions_json(const std::vector<CollisionEvent>& collisions) {
  nlohmann::json out = nlohmann::json::array();
  for (const auto& c : collisions) out.push_back({{"time_s", c.time_s}, {"collider", c.collider}, {"victim", c.victim}});
  return out;
}

}  // namespace racer::sumo
