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
  // How "amplification" is measured (each is a per-vehicle factor, > 1: disturbances grow):
  //  kLinks        (platoon) geometric mean over equipped vehicles of their speed standard deviation
  //                over their predecessor's, over [from_s, end].
  //  kRingGrowth   (ring) a closed ring has no first and last vehicle: around the loop the link
  //                ratios multiply to 1 and, once the pulse has gone round, every vehicle has the
  //                same spread. What grows or decays is the disturbance itself: the spread of speeds
  //                across all vehicles, sigma(t). Its growth rate g (least squares on ln sigma over
  //                [growth_from_s, end]) times the time T the disturbance takes to pass from one
  //                vehicle to the next (median lag of the cross-correlation of consecutive vehicles'
  //                speeds) gives the factor exp(g T).
  //  kPulseFollowers (bottleneck) the followers of the pulsed vehicle (traces in insertion order,
  //                single lane): D_k = RMS over the section [section_x0, section_x1] (trace positions)
  //                of v_k(x) - v_ref(x), v_ref the pointwise median of the 3 vehicles ahead of the
  //                pulsed one (the unperturbed flow); the factor is exp(slope) of ln D_k against k
  //                over the pulsed vehicle and its next `followers` followers. This is string
  //                stability where the neck is saturated (its vehicles follow at equilibrium spacing);
  //                in a neck the demand does not fill, the followers drive at the speed limit with
  //                slack and damp the pulse whatever the model (envelope_check says which).
  enum class Amplification { kLinks, kRingGrowth, kPulseFollowers };
  Amplification amplification = Amplification::kLinks;
  double growth_from_s = 0.0;
  std::string pulsed_vehicle;
  double section_x0 = 0.0, section_x1 = 0.0;
  int followers = 20;
};

// Column names, in the order run_metrics() returns them.
const std::vector<std::string>& run_metric_names();

// throughput_veh_h   vehicles per hour over the loop after from_s (the SUMO induction loop where
//                    the study has one on a straight road, else the virtual loop)
// max_flow_veh_h     the largest flow over any flow_window_s window (virtual loop)
// mean_speed_mps, speed_sd_mps  over all vehicle-steps after from_s
// stop_share         share of vehicle-steps slower than stop_below_mps
// stops_per_vehicle  stop events per vehicle (stop-and-go indicator)
// amplification      per-vehicle growth factor of a disturbance (options.amplification, above);
//                    > 1: disturbances grow. NaN where there was no disturbance to measure.
// max_amplification  kLinks: the largest link ratio; kPulseFollowers: the largest D_{k+1}/D_k
//                    (over links whose D_k > 0.01 m/s);
//                    kRingGrowth: the factor over the first half of the window (early growth)
// collisions, min_ttc_s (capped), min_gap_m, fallbacks
// safety_interventions  per 1000 vehicle-steps of the model's vehicles, steps where SUMO's safe speed
//                    changed the model's command (--safety sumo; 0 with it off or without a model)
// handover_share     fraction of those vehicle-steps SUMO's model drove (outside the envelope, or released)
// own_command_share  of those vehicle-steps with something to follow (free road left out), the share
//                    the model drove as it commanded: learned + own physics (NaN without such a step)
// learned_share, own_physics_share, free_road_share, safe_speed_bounded_share, handed_to_sumo_share
//                    who drove those vehicle-steps, each a share of all of them (they sum to 1; the
//                    controller's metrics "drivers", control/controller.h; NaN without a model)
// model_vehicle_steps  those vehicle-steps (the weight of the shares when runs are pooled)
// fuel_l_100km, co2_g_km             fleet fuel (l/100 km) and CO2 (g/km) over every vehicle, then
// ..._equipped, ..._human            over the equipped (model-driven or SUMO's ACC) and the human ones
// bounded_<cause>_share  why SUMO's safe speed bounded the model's commands, each cause's share of
//                    the bounded steps (drivers.interventions_by_cause, control/controller.h: car_following,
//                    cut_in, own_lane_change, merge_or_junction, signal, road_ahead, insertion; NaN
//                    without a bounded step)
//                                    (totals over total distance, SUMO's emission model)
// Runs of study/scenario_run.h (the on-ramp, a user's scenario) carry metrics["traffic"], computed
// from every vehicle's trip: throughput (arrivals per hour after from_s), max flow (arrivals), mean
// speed (distance over time), stop share (time below 0.1 m/s) and stops per vehicle come from
// there; their speed spread and amplification are NaN (the traces hold only the model-driven
// vehicles, and on several lanes "the vehicle ahead" is no fixed chain).
std::vector<double> run_metrics(const StudyResult& result, const RunMetricsOptions& options);

}  // namespace racer::sumo
