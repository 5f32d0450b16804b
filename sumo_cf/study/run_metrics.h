#pragma once
// The flat numbers one sweep run contributes to the results CSV, computed the same way for every
// scenario from the recorded traces and the study's metrics JSON.
#include <string>
#include <utility>
#include <vector>

#include "study/study.h"

namespace racer::sumo {

struct RunMetricsOptions {
  double from_s = 0.0;          // statistics over t >= from_s (after the warm-up / disturbance start)
  // The loop (virtual induction loop on the traces' position axis): crossings of loop_x_m, and on a
  // ring of every loop_x_m + k * ring_length_m.
  double loop_x_m = 0.0;
  double ring_length_m = 0.0;   // 0: a straight road
  double flow_window_s = 60.0;  // "maximum sustained flow": the best window of this length
  double stop_below_mps = 1.0, moving_above_mps = 3.0;  // a stop: below after having been above
  double ttc_cap_s = 60.0;      // no conflict counts as this (keeps means and CIs finite)
  // Amplification window [from_s, amplification_until_s] (0: to the end). On a ring a disturbance
  // keeps circulating and every vehicle ends up with the same spread, so the ring measures the
  // first pass of the perturbation only, along the chain upstream of the perturbed vehicle 0
  // (whose own link, closing the loop, is left out: around the full loop the ratios multiply to 1).
  double amplification_until_s = 0.0;
};

// Column names, in the order run_metrics() returns them.
const std::vector<std::string>& run_metric_names();

// throughput_veh_h   vehicles per hour over the loop after from_s (the SUMO induction loop where
//                    the study has one on a straight road, else the virtual loop)
// max_flow_veh_h     the largest flow over any flow_window_s window (virtual loop)
// mean_speed_mps, speed_sd_mps  over all vehicle-steps after from_s
// stop_share         share of vehicle-steps slower than stop_below_mps
// stops_per_vehicle  stop events per vehicle (stop-and-go indicator)
// amplification      geometric mean over equipped vehicles (role controlled/equipped) of the
//                    ratio of their speed standard deviation to their predecessor's over the
//                    common time after from_s; > 1: disturbances grow along the equipped vehicles
// max_amplification  the largest of those link ratios
// collisions, min_ttc_s (capped), min_gap_m, fallbacks
// fuel_l_100km, co2_g_km             fleet fuel (l/100 km) and CO2 (g/km) over every vehicle, then
// ..._equipped, ..._human            over the equipped (model-driven or SUMO's ACC) and the human ones
//                                    (totals over total distance, SUMO's emission model)
// Runs of study/scenario_run.h (the on-ramp, a user's scenario) carry metrics["traffic"], computed
// from every vehicle's trip: throughput (arrivals per hour after from_s), max flow (arrivals), mean
// speed (distance over time), stop share (time below 0.1 m/s) and stops per vehicle come from
// there; their speed spread and amplification are NaN (the traces hold only the model-driven
// vehicles, and on several lanes "the vehicle ahead" is no fixed chain).
std::vector<double> run_metrics(const StudyResult& result, const RunMetricsOptions& options);

}  // namespace racer::sumo
