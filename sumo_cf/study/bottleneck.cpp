#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <memory>
#include <unordered_map>

#include "common/error.h"
#include "control/controller.h"
#include "measure/emissions.h"
#include "measure/metrics.h"
#include "study/road_drivers.h"
#include "study/study.h"

namespace racer::sumo {

StudyResult run_bottleneck(const CarFollowingModel* model, const BottleneckOptions& o) {
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  if (!(o.controlled_share >= 0.0 && o.controlled_share <= 1.0)) {
    throw InputError("the controlled share must be within [0, 1]");
  }
  RoadDrivers::check(model, o.fleet);
  const double dt = o.common.session.step_length_s;
  const nlohmann::json envelope_check =
      model ? report_envelope_check(check_bottleneck(*model, o.common.envelope, o.road.speed_limit, o.road.neck_speed_limit,
                                                     o.road.vehicles_per_hour, o.common.type.length_m),
                                    o.common)
            : nlohmann::json(nullptr);
  // A fleet's makes, each checked against the road as a single model is.
  std::vector<nlohmann::json> make_checks;
  for (const FleetEntry& e : o.fleet) {
    make_checks.push_back(report_envelope_check(check_bottleneck(*e.model, e.envelope, o.road.speed_limit, o.road.neck_speed_limit,
                                                                 o.road.vehicles_per_hour, o.common.type.length_m),
                                                o.common));
  }
  const bool driven = model != nullptr || !o.fleet.empty();
  const Scenario sc = build_bottleneck(o.common.work_dir / "scenario", o.road, o.common.type, o.common.netconvert);
  const MixedTraffic& mix = o.common.mixed;
  const std::vector<bool> equipped = apply_mixed_flow(sc, o.common.type, mix, o.road);
  SessionOptions so = o.common.session;
  so.net_file = sc.net_file;
  so.route_files = {sc.route_file};
  so.additional_files = {sc.additional_file};
  so.work_dir = o.common.work_dir;
  ControllerOptions co = driven ? controller_options(o.common, so) : ControllerOptions{};
  Session session(so);
  SumoBackend& api = session.api();

  if (driven) co.zones = {SpeedZone{"upstream", edge_lengths(sc.net_file, {"upstream"}).front(), o.road.neck_speed_limit}};
  RoadDrivers drivers(model, o.fleet, co, mix.seed);
  StudyResult res;
  std::unordered_map<std::string, std::size_t> trace_of;
  std::vector<VehicleTrace> traces;
  std::vector<std::string> active;
  DetectorCounter detector(sc.detectors.front());
  std::size_t inserted = 0;
  double credit = 0.0;  // every-k-th selection with a fractional k (Bresenham style)
  const auto rows = static_cast<std::size_t>(std::llround(o.road.duration_s / dt));
  // The braking pulse: from row p0 (inclusive) to p1 (exclusive) of the loop below.
  const double perturb_at = o.perturb_at_s < 0.0 ? o.warmup_s : o.perturb_at_s;
  const auto p0 = static_cast<std::size_t>(std::llround(perturb_at / dt));
  const auto p1 = p0 + static_cast<std::size_t>(std::llround(std::max(0.0, o.perturb_s) / dt));
  const double neck_middle = 0.5 * (o.road.neck_end_m - o.road.neck_start_m);  // on the neck edge
  std::string pulsed;
  double pulsed_speed = 0.0, pulsed_from = kNaN;
  const auto start = std::chrono::steady_clock::now();
  for (std::size_t k = 0; k < rows; ++k) {
    session.step();
    ++res.steps;
    const double t = static_cast<double>(k + 1) * dt;
    for (const auto& id : api.arrived_ids()) {
      drivers.remove(id);
      std::erase(active, id);
    }
    for (const auto& id : api.departed_ids()) {
      ++inserted;
      active.push_back(id);
      bool controlled = false, is_equipped = true;
      if (mix.enabled) {
        // The route file typed every vehicle by the seeded assignment; the model takes the equipped.
        const std::size_t n = flow_index(id);
        is_equipped = n < equipped.size() && equipped[n];
        controlled = drivers.any() && is_equipped;
      } else {
        credit += o.controlled_share;
        controlled = drivers.any() && credit >= 1.0 - 1e-9;
        if (controlled) credit -= 1.0;
      }
      if (controlled) drivers.take(id).add(api, id, Mode::kControlled);
      if (o.common.record) {
        trace_of[id] = traces.size();
        traces.push_back({});
        traces.back().id = id;
        traces.back().role = controlled ? "controlled" : !mix.enabled ? "sumo" : is_equipped ? "equipped" : "human";
      }
    }
    if (o.perturb_decel > 0.0 && k == p0) {
      double best = std::numeric_limits<double>::infinity();
      for (const auto& id : active) {
        if (api.road_id(id) != "neck") continue;
        const double d = std::abs(api.lane_position(id) - neck_middle);
        if (d < best) { best = d; pulsed = id; }
      }
      if (!pulsed.empty()) {
        pulsed_speed = api.speed(pulsed);
        pulsed_from = api.odometer(pulsed);
        if (Controller* c = drivers.of(pulsed)) c->set_mode(pulsed, Mode::kScripted);
        else api.set_speed_mode(pulsed, 0);
      }
    }
    const bool pulse_on = !pulsed.empty() && k >= p0 && k < p1 && std::find(active.begin(), active.end(), pulsed) != active.end();
    if (pulse_on) {
      pulsed_speed = std::max(0.0, pulsed_speed - o.perturb_decel * dt);
      if (Controller* c = drivers.of(pulsed)) c->set_scripted_speed(pulsed, pulsed_speed);
      else api.set_speed(pulsed, pulsed_speed);
    }
    if (!pulsed.empty() && k == p1 && std::find(active.begin(), active.end(), pulsed) != active.end()) {
      if (Controller* c = drivers.of(pulsed)) {
        c->set_mode(pulsed, Mode::kControlled);
      } else {
        api.set_speed(pulsed, -1.0);
        api.set_speed_mode(pulsed, 31);
      }
    }
    drivers.step(api);
    if (o.common.record) {
      for (const auto& id : active) {
        double s = kNaN, vl = kNaN;
        int mode = 3;
        const Controller* c = drivers.of(id);
        if (c && c->vehicle(id).mode != Mode::kReleased) {
          const auto& cv = c->vehicle(id);
          mode = trace_mode(cv.mode);
          if (cv.has_leader) { s = cv.state.s; vl = cv.state.vl; }
        } else {
          if (c) mode = 2;
          const auto lead = api.leader(id, 200.0);
          if (!lead.id.empty()) { s = lead.gap_minus_min_gap + api.min_gap(id); vl = api.speed(lead.id); }
        }
        traces[trace_of[id]].push(t, api.odometer(id), api.speed(id), dt, s, vl, mode);
      }
    }
    detector.observe(api, t, o.warmup_s);
  }
  res.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  res.collisions = session.close();
  const SafetyMetrics safety = safety_metrics(traces, res.collisions, 0.0);
  nlohmann::json m;
  m["scenario"] = "bottleneck";
  m["backend"] = to_string(so.backend);
  m["model"] = model ? model->kind() : !o.fleet.empty() ? "fleet" : "sumo:" + o.common.type.car_follow_model;
  m["road"] = {{"length_m", sc.route_length_m}, {"neck_start_m", o.road.neck_start_m}, {"neck_end_m", o.road.neck_end_m},
               {"speed_limit_mps", o.road.speed_limit}, {"neck_speed_limit_mps", o.road.neck_speed_limit},
               {"demand_veh_per_h", o.road.vehicles_per_hour}};
  if (mix.enabled) {
    m["equipped_share"] = mix.share;
    m["human_model"] = mix.human_model;
    m["human_sigma"] = mix.sigma;
  }
  m["envelope_check"] = envelope_check;
  m["perturbation"] = {{"vehicle", pulsed.empty() ? nlohmann::json(nullptr) : nlohmann::json(pulsed)},
                       {"at_s", perturb_at}, {"for_s", o.perturb_s}, {"decel_mps2", o.perturb_decel},
                       {"odometer_m", number_or_null(pulsed_from)}};
  m["controlled_share"] = driven ? (mix.enabled ? mix.share : o.controlled_share) : 0.0;
  m["inserted"] = inserted;
  m["dt_s"] = dt;
  m["steps"] = res.steps;
  m["collisions"] = safety.collisions;
  m["collision_events"] = collisions_json(res.collisions);
  m["min_gap_m"] = number_or_null(safety.min_gap_m);
  m["min_ttc_s"] = number_or_null(safety.min_ttc_s);
  m["detector"] = detector.to_json(o.road.duration_s - o.warmup_s);
  m["wall_time_s"] = res.wall_s;
  m["steps_per_s"] = res.wall_s > 0 ? static_cast<double>(res.steps) / res.wall_s : 0.0;
  const auto fuel = add_fuel_metrics(m, session, trace_roles(traces));
  m.update(drivers.any() ? drivers.metrics_json(res.collisions, fuel, session) : no_controller_metrics());
  for (std::size_t i = 0; i < make_checks.size() && m.contains("fleet"); ++i) m["fleet"][i]["envelope_check"] = make_checks[i];
  res.vehicles_csv = vehicles_csv(fuel);
  res.metrics = std::move(m);
  res.traces = std::move(traces);
  return res;
}

}  // namespace racer::sumo
