#include "study/run_metrics.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "study/emissions.h"

namespace racer::sumo {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

double json_number(const nlohmann::json& m, const char* key, double fallback) {
  if (!m.contains(key) || !m.at(key).is_number()) return fallback;
  return m.at(key).get<double>();
}

// Speed standard deviation of `tr` over [t0, t1].
double speed_sd(const VehicleTrace& tr, double t0, double t1) {
  double sum = 0.0, sum2 = 0.0;
  std::size_t n = 0;
  for (std::size_t k = 0; k < tr.t.size(); ++k) {
    if (tr.t[k] < t0 - 1e-9 || tr.t[k] > t1 + 1e-9) continue;
    sum += tr.v[k];
    sum2 += tr.v[k] * tr.v[k];
    ++n;
  }
  if (n < 2) return kNaN;
  const double mean = sum / static_cast<double>(n);
  return std::sqrt(std::max(0.0, sum2 / static_cast<double>(n) - mean * mean));
}

bool equipped_role(const std::string& role) { return role == "controlled" || role == "equipped"; }

// Times at which the trace's position passes loop_x (+ k * ring_length).
void crossings(const VehicleTrace& tr, const RunMetricsOptions& o, std::vector<double>& out) {
  for (std::size_t k = 1; k < tr.t.size(); ++k) {
    const double a = tr.x[k - 1] - o.loop_x_m, b = tr.x[k] - o.loop_x_m;
    if (!std::isfinite(a) || !std::isfinite(b)) continue;
    const bool crossed = o.ring_length_m > 0 ? std::floor(b / o.ring_length_m) > std::floor(a / o.ring_length_m)
                                             : (a < 0.0 && b >= 0.0);
    if (crossed) out.push_back(tr.t[k]);
  }
}

}  // namespace

const std::vector<std::string>& run_metric_names() {
  static const std::vector<std::string> names{
      "throughput_veh_h", "max_flow_veh_h", "mean_speed_mps", "speed_sd_mps", "stop_share", "stops_per_vehicle",
      "amplification", "max_amplification", "collisions", "min_ttc_s", "min_gap_m", "fallbacks",
      "fuel_l_100km", "fuel_l_100km_equipped", "fuel_l_100km_human", "co2_g_km", "co2_g_km_equipped", "co2_g_km_human"};
  return names;
}

std::vector<double> run_metrics(const StudyResult& r, const RunMetricsOptions& o) {
  const auto& traces = r.traces;
  double t_end = o.from_s;
  for (const auto& tr : traces) {
    if (!tr.t.empty()) t_end = std::max(t_end, tr.t.back());
  }
  const double observed = t_end - o.from_s;

  // Flow through the loop.
  std::vector<double> times;
  for (const auto& tr : traces) crossings(tr, o, times);
  std::erase_if(times, [&](double t) { return t < o.from_s; });
  std::sort(times.begin(), times.end());
  double throughput = observed > 0 ? 3600.0 * static_cast<double>(times.size()) / observed : kNaN;
  const auto& m = r.metrics;
  if (o.ring_length_m <= 0 && m.contains("detector") && m["detector"].contains("flow_veh_per_h") &&
      m["detector"]["flow_veh_per_h"].is_number()) {
    throughput = m["detector"]["flow_veh_per_h"].get<double>();
  }
  double max_flow = kNaN;
  if (observed >= o.flow_window_s) {
    std::size_t best = 0, lo = 0;
    for (std::size_t hi = 0; hi < times.size(); ++hi) {
      while (times[hi] - times[lo] >= o.flow_window_s) ++lo;
      best = std::max(best, hi - lo + 1);
    }
    max_flow = 3600.0 * static_cast<double>(best) / o.flow_window_s;
  }

  // Speeds and stops.
  double sum = 0.0, sum2 = 0.0;
  std::size_t n = 0, stopped = 0, stops = 0, vehicles = 0;
  for (const auto& tr : traces) {
    bool seen = false, moving = false;
    for (std::size_t k = 0; k < tr.t.size(); ++k) {
      if (tr.t[k] < o.from_s) continue;
      seen = true;
      const double v = tr.v[k];
      sum += v;
      sum2 += v * v;
      ++n;
      if (v < o.stop_below_mps) {
        ++stopped;
        if (moving) ++stops;
        moving = false;
      } else if (v > o.moving_above_mps) {
        moving = true;
      }
    }
    if (seen) ++vehicles;
  }
  double mean = n ? sum / static_cast<double>(n) : kNaN;
  double sd = n ? std::sqrt(std::max(0.0, sum2 / static_cast<double>(n) - mean * mean)) : kNaN;

  // Amplification along the equipped vehicles: each against the vehicle right ahead of it.
  double log_sum = 0.0, worst = kNaN;
  std::size_t links = 0;
  for (std::size_t i = 0; i < traces.size(); ++i) {
    if (!equipped_role(traces[i].role) || traces[i].t.empty()) continue;
    if (i == 0) continue;
    const VehicleTrace& lead = traces[i - 1];
    if (lead.t.empty()) continue;
    const double t0 = std::max({o.from_s, traces[i].t.front(), lead.t.front()});
    double t1 = std::min(traces[i].t.back(), lead.t.back());
    if (o.amplification_until_s > 0.0) t1 = std::min(t1, o.amplification_until_s);
    if (t1 - t0 < 10.0) continue;  // too short an overlap to say anything
    // A leader that hardly moved gives no disturbance to amplify (and a ratio of noise).
    const double lead_sd = speed_sd(lead, t0, t1);
    if (!(lead_sd > 0.05)) continue;
    const double ratio = speed_sd(traces[i], t0, t1) / lead_sd;
    if (!std::isfinite(ratio) || ratio <= 0.0) continue;
    log_sum += std::log(ratio);
    worst = std::isfinite(worst) ? std::max(worst, ratio) : ratio;
    ++links;
  }
  const double amplification = links ? std::exp(log_sum / static_cast<double>(links)) : kNaN;
  double ttc = json_number(m, "min_ttc_s", o.ttc_cap_s);
  ttc = std::min(ttc, o.ttc_cap_s);
  double stop_share = n ? static_cast<double>(stopped) / static_cast<double>(n) : kNaN;
  double stops_per_vehicle = vehicles ? static_cast<double>(stops) / static_cast<double>(vehicles) : kNaN;
  double amp = amplification;
  if (m.contains("traffic") && m["traffic"].is_object()) {
    const auto& tr = m["traffic"];
    throughput = json_number(tr, "throughput_veh_h", kNaN);
    max_flow = json_number(tr, "max_flow_veh_h", kNaN);
    mean = json_number(tr, "mean_speed_mps", kNaN);
    sd = kNaN;
    stop_share = json_number(tr, "stop_share", kNaN);
    stops_per_vehicle = json_number(tr, "stops_per_vehicle", kNaN);
    amp = kNaN;
    worst = kNaN;
  }
  const nlohmann::json fuel = m.contains("fuel") ? m["fuel"] : nlohmann::json();
  return {throughput,
          max_flow,
          mean,
          sd,
          stop_share,
          stops_per_vehicle,
          amp,
          worst,
          json_number(m, "collisions", kNaN),
          ttc,
          json_number(m, "min_gap_m", kNaN),
          json_number(m, "fallbacks", 0.0),
          fleet_fuel_l_per_100km(fuel, "all"),
          fleet_fuel_l_per_100km(fuel, "equipped"),
          fleet_fuel_l_per_100km(fuel, "human"),
          fleet_co2_g_per_km(fuel, "all"),
          fleet_co2_g_per_km(fuel, "equipped"),
          fleet_co2_g_per_km(fuel, "human")};
}

}  // namespace racer::sumo
