#include "measure/run_metrics.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "measure/emissions.h"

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

// Least-squares slope of y against x (NaN with fewer than 2 distinct points).
double slope(const std::vector<double>& x, const std::vector<double>& y) {
  const std::size_t n = x.size();
  if (n < 2) return kNaN;
  double mx = 0.0, my = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    mx += x[i];
    my += y[i];
  }
  mx /= static_cast<double>(n);
  my /= static_cast<double>(n);
  double sxy = 0.0, sxx = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    sxy += (x[i] - mx) * (y[i] - my);
    sxx += (x[i] - mx) * (x[i] - mx);
  }
  return sxx > 0.0 ? sxy / sxx : kNaN;
}

// kLinks: each equipped vehicle against the vehicle right ahead of it.
void link_amplification(const std::vector<VehicleTrace>& traces, const RunMetricsOptions& o, double& amplification,
                        double& worst) {
  double log_sum = 0.0;
  std::size_t links = 0;
  for (std::size_t i = 1; i < traces.size(); ++i) {
    if (!equipped_role(traces[i].role) || traces[i].t.empty()) continue;
    const VehicleTrace& lead = traces[i - 1];
    if (lead.t.empty()) continue;
    const double t0 = std::max({o.from_s, traces[i].t.front(), lead.t.front()});
    const double t1 = std::min(traces[i].t.back(), lead.t.back());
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
  if (links) amplification = std::exp(log_sum / static_cast<double>(links));
}

// kRingGrowth (run_metrics.h). Ring traces share one time grid; trace i follows trace i-1 and
// trace 0 follows the last.
void ring_growth(const std::vector<VehicleTrace>& traces, const RunMetricsOptions& o, double& amplification,
                 double& early) {
  const std::size_t n = traces.size();
  if (n < 3) return;
  std::size_t rows = traces[0].t.size();
  for (const auto& tr : traces) rows = std::min(rows, tr.t.size());
  std::size_t k0 = 0;
  while (k0 < rows && traces[0].t[k0] < o.growth_from_s - 1e-9) ++k0;
  if (rows < k0 + 100) return;
  // Deviation of every vehicle from the mean speed at each step, and the spread sigma(t).
  std::vector<std::vector<double>> dev(n, std::vector<double>(rows - k0));
  std::vector<double> tt, ln_sigma;
  for (std::size_t k = k0; k < rows; ++k) {
    double mean = 0.0;
    for (const auto& tr : traces) mean += tr.v[k];
    mean /= static_cast<double>(n);
    double ss = 0.0;
    for (std::size_t i = 0; i < n; ++i) {
      dev[i][k - k0] = traces[i].v[k] - mean;
      ss += dev[i][k - k0] * dev[i][k - k0];
    }
    const double sigma = std::sqrt(ss / static_cast<double>(n));
    if (!(sigma > 1e-9)) continue;  // no disturbance left to measure (or none yet)
    tt.push_back(traces[0].t[k]);
    ln_sigma.push_back(std::log(sigma));
  }
  if (tt.size() < 100) return;
  const double g = slope(tt, ln_sigma);
  const std::size_t half = tt.size() / 2;
  const double g_early =
      slope(std::vector<double>(tt.begin(), tt.begin() + static_cast<std::ptrdiff_t>(half)),
            std::vector<double>(ln_sigma.begin(), ln_sigma.begin() + static_cast<std::ptrdiff_t>(half)));
  // The time the disturbance takes from one vehicle to the next: over the first minute of the
  // window (where it is still strong), the lag in [0, 10 s] that best correlates each vehicle's
  // deviation with its leader's, median over the links.
  const double dt = traces[0].t.size() > 1 ? traces[0].t[1] - traces[0].t[0] : 0.1;
  const auto span = std::min<std::size_t>(rows - k0, static_cast<std::size_t>(std::llround(60.0 / dt)));
  const auto max_lag = static_cast<std::size_t>(std::llround(10.0 / dt));
  if (span <= max_lag + 10) return;
  std::vector<double> lags;
  for (std::size_t i = 0; i < n; ++i) {
    const auto& f = dev[i];
    const auto& l = dev[i == 0 ? n - 1 : i - 1];
    double best = -1.0;
    std::size_t best_lag = 0;
    for (std::size_t lag = 0; lag <= max_lag; ++lag) {
      double sfl = 0.0, sff = 0.0, sll = 0.0;
      for (std::size_t k = lag; k < span; ++k) {
        sfl += f[k] * l[k - lag];
        sff += f[k] * f[k];
        sll += l[k - lag] * l[k - lag];
      }
      const double c = sff > 0.0 && sll > 0.0 ? sfl / std::sqrt(sff * sll) : -1.0;
      if (c > best) {
        best = c;
        best_lag = lag;
      }
    }
    if (best > 0.0) lags.push_back(static_cast<double>(best_lag) * dt);
  }
  if (lags.empty()) return;
  std::nth_element(lags.begin(), lags.begin() + static_cast<std::ptrdiff_t>(lags.size() / 2), lags.end());
  const double per_vehicle = std::max(lags[lags.size() / 2], dt);
  amplification = std::exp(g * per_vehicle);
  early = std::exp(g_early * per_vehicle);
}

// v(x) of a trace at each grid position by linear interpolation in x (positions never decrease;
// where the vehicle stood, the first sample at that position). NaN outside the trace.
std::vector<double> speed_over(const VehicleTrace& tr, const std::vector<double>& grid) {
  std::vector<double> out(grid.size(), kNaN);
  std::size_t j = 0;
  for (std::size_t g = 0; g < grid.size(); ++g) {
    while (j < tr.x.size() && !(tr.x[j] >= grid[g])) ++j;
    if (j == 0 || j >= tr.x.size()) continue;
    const double x0 = tr.x[j - 1], x1 = tr.x[j];
    out[g] = x1 > x0 ? tr.v[j - 1] + (tr.v[j] - tr.v[j - 1]) * (grid[g] - x0) / (x1 - x0) : tr.v[j];
  }
  return out;
}

// kPulseFollowers (run_metrics.h).
void pulse_followers(const std::vector<VehicleTrace>& traces, const RunMetricsOptions& o, double& amplification,
                     double& worst) {
  std::size_t p = traces.size();
  for (std::size_t i = 0; i < traces.size(); ++i) {
    if (traces[i].id == o.pulsed_vehicle) p = i;
  }
  if (p == traces.size() || p == 0 || !(o.section_x1 > o.section_x0)) return;
  std::vector<double> grid;
  for (double x = o.section_x0; x <= o.section_x1 + 1e-9; x += 1.0) grid.push_back(x);
  std::vector<std::vector<double>> ahead;
  for (std::size_t i = p >= 3 ? p - 3 : 0; i < p; ++i) ahead.push_back(speed_over(traces[i], grid));
  std::vector<double> ref(grid.size(), kNaN);
  for (std::size_t g = 0; g < grid.size(); ++g) {
    std::vector<double> vals;
    for (const auto& a : ahead) {
      if (std::isfinite(a[g])) vals.push_back(a[g]);
    }
    if (vals.empty()) continue;
    std::sort(vals.begin(), vals.end());
    ref[g] = vals[vals.size() / 2];
  }
  std::vector<double> rank, ln_d;
  double prev = kNaN;
  for (std::size_t k = p; k < traces.size() && k <= p + static_cast<std::size_t>(std::max(1, o.followers)); ++k) {
    const auto v = speed_over(traces[k], grid);
    double ss = 0.0;
    std::size_t cnt = 0;
    for (std::size_t g = 0; g < grid.size(); ++g) {
      if (!std::isfinite(v[g]) || !std::isfinite(ref[g])) continue;
      ss += (v[g] - ref[g]) * (v[g] - ref[g]);
      ++cnt;
    }
    if (cnt < grid.size() * 9 / 10) break;  // it did not drive through the whole section (run ended)
    const double d = std::max(std::sqrt(ss / static_cast<double>(cnt)), 1e-6);
    // (A link whose input had all but vanished gives a ratio of noise: not a worst case.)
    if (prev > 0.01) worst = std::isfinite(worst) ? std::max(worst, d / prev) : d / prev;
    prev = d;
    rank.push_back(static_cast<double>(k - p));
    ln_d.push_back(std::log(d));
  }
  if (rank.size() < 3) return;
  amplification = std::exp(slope(rank, ln_d));
}

}  // namespace

const std::vector<std::string>& run_metric_names() {
  static const std::vector<std::string> names{
      "throughput_veh_h", "max_flow_veh_h", "mean_speed_mps", "speed_sd_mps", "stop_share", "stops_per_vehicle",
      "amplification", "max_amplification", "collisions", "min_ttc_s", "min_gap_m", "fallbacks",
      "safety_interventions", "handover_share", "own_command_share", "learned_share", "own_physics_share",
      "free_road_share", "safe_speed_bounded_share", "handed_to_sumo_share", "model_vehicle_steps",
      "fuel_l_100km", "fuel_l_100km_equipped", "fuel_l_100km_human", "co2_g_km", "co2_g_km_equipped", "co2_g_km_human",
      "bounded_car_following_share", "bounded_cut_in_share", "bounded_own_lane_change_share",
      "bounded_merge_or_junction_share", "bounded_road_ahead_share", "bounded_insertion_share", "signal_stop_share",
      "red_light_violations", "scheduled_stop_share"};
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

  double amplification = kNaN, worst = kNaN;
  switch (o.amplification) {
    case RunMetricsOptions::Amplification::kLinks: link_amplification(traces, o, amplification, worst); break;
    case RunMetricsOptions::Amplification::kRingGrowth: ring_growth(traces, o, amplification, worst); break;
    case RunMetricsOptions::Amplification::kPulseFollowers: pulse_followers(traces, o, amplification, worst); break;
  }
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
  const nlohmann::json drivers = m.contains("drivers") ? m["drivers"] : nlohmann::json::object();
  const nlohmann::json causes =
      drivers.contains("interventions_by_cause") ? drivers["interventions_by_cause"] : nlohmann::json::object();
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
          json_number(m, "safety_interventions", 0.0),
          json_number(m, "handover_share", 0.0),
          json_number(m, "own_command_share", kNaN),
          json_number(drivers, "learned_share", kNaN),
          json_number(drivers, "own_physics_share", kNaN),
          json_number(drivers, "free_road_share", kNaN),
          json_number(drivers, "safe_speed_bounded_share", kNaN),
          json_number(drivers, "handed_to_sumo_share", kNaN),
          json_number(m, "responsible_vehicle_steps", 0.0),
          fleet_fuel_l_per_100km(fuel, "all"),
          fleet_fuel_l_per_100km(fuel, "equipped"),
          fleet_fuel_l_per_100km(fuel, "human"),
          fleet_co2_g_per_km(fuel, "all"),
          fleet_co2_g_per_km(fuel, "equipped"),
          fleet_co2_g_per_km(fuel, "human"),
          json_number(causes, "car_following_share", kNaN),
          json_number(causes, "cut_in_share", kNaN),
          json_number(causes, "own_lane_change_share", kNaN),
          json_number(causes, "merge_or_junction_share", kNaN),
          json_number(causes, "road_ahead_share", kNaN),
          json_number(causes, "insertion_share", kNaN),
          json_number(drivers, "signal_stop_share", kNaN),
          json_number(m, "red_light_violations", 0.0),
          json_number(drivers, "scheduled_stop_share", kNaN)};
}

}  // namespace racer::sumo
