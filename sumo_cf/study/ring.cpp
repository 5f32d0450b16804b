#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <memory>

#include "common/error.h"
#include "control/controller.h"
#include "measure/emissions.h"
#include "measure/metrics.h"
#include "study/road_drivers.h"
#include "study/study.h"

namespace racer::sumo {

StudyResult run_ring(const CarFollowingModel* model, const RingOptions& o) {
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  if (o.vehicles < 2) throw InputError("the ring needs at least 2 vehicles");
  const double dt = o.common.session.step_length_s;
  const double spacing = o.ring.circumference_m / o.vehicles;
  if (spacing <= o.common.type.length_m + 0.5) {
    throw InputError("the ring is too short for " + std::to_string(o.vehicles) + " vehicles of " +
                     std::to_string(o.common.type.length_m) + " m");
  }
  if (!(o.duration_s > 0.0)) throw InputError("the ring duration must be > 0 s");
  RoadDrivers::check(model, o.fleet);
  const nlohmann::json envelope_check =
      model ? report_envelope_check(check_ring(*model, o.common.envelope, o.ring.circumference_m, o.vehicles,
                                               o.common.type.length_m),
                                    o.common)
            : nlohmann::json(nullptr);
  // A fleet's makes, each checked against the ring as a single model is.
  std::vector<nlohmann::json> make_checks;
  for (const FleetEntry& e : o.fleet) {
    make_checks.push_back(report_envelope_check(check_ring(*e.model, e.envelope, o.ring.circumference_m, o.vehicles,
                                                           o.common.type.length_m), o.common));
  }
  const bool driven = model != nullptr || !o.fleet.empty();
  // Evenly spaced, vehicle 0 ahead: vehicle i's front is i spacings behind vehicle 0's.
  const double quarter = o.ring.circumference_m / 4.0;
  std::vector<VehiclePlacement> placements;
  std::vector<std::string> ids;
  std::vector<double> start_x;
  for (int i = 0; i < o.vehicles; ++i) {
    const double x = o.ring.circumference_m - 1.0 - i * spacing;  // distance from the start of q0
    int edge = std::min(3, static_cast<int>(x / quarter));
    char id[16];
    std::snprintf(id, sizeof(id), "v%02d", i);
    ids.push_back(id);
    start_x.push_back(x);
    placements.push_back({id, edge, x - edge * quarter, o.initial_speed});
  }
  // The real lane lengths differ from the drawn quarter circles by millimetres; positions are
  // validated against the built network.
  // Enough laps for the fastest a vehicle may drive (its vType's maxSpeed) for the whole run, plus two.
  RingSpec ring = o.ring;
  ring.laps = std::min(ring.laps, static_cast<int>(std::ceil(o.duration_s * o.common.type.max_speed / o.ring.circumference_m)) + 2);
  const Scenario sc = build_ring(o.common.work_dir / "scenario", ring, o.common.type, placements, o.common.netconvert);
  const MixedTraffic& mix = o.common.mixed;
  const std::vector<bool> equipped = mix.assignment(ids.size());
  apply_mixed_vehicles(sc, o.common.type, mix, ids, equipped);
  // Vehicle 0 is scripted during the perturbation by the controller when the model drives it,
  // through SUMO's setSpeed otherwise.
  const bool v0_by_controller = driven && equipped[0];

  SessionOptions so = o.common.session;
  so.net_file = sc.net_file;
  so.route_files = {sc.route_file};
  so.additional_files = {sc.additional_file};
  so.work_dir = o.common.work_dir;
  ControllerOptions co = driven ? controller_options(o.common, so) : ControllerOptions{};
  Session session(so);
  SumoBackend& api = session.api();
  session.step();
  if (api.vehicle_ids().size() != ids.size()) {
    throw InputError("SUMO did not insert all " + std::to_string(ids.size()) + " ring vehicles at t = 0");
  }
  // getLeader on a ring finds the leader across the edge ends only when the look-ahead covers
  // the ring (measured on 1.15), so look a whole lap ahead.
  co.lookahead_m = sc.route_length_m;
  RoadDrivers drivers(model, o.fleet, co, mix.seed);
  if (drivers.any()) {
    for (std::size_t i = 0; i < ids.size(); ++i) {
      if (!equipped[i]) continue;
      Controller& c = drivers.take(ids[i]);
      c.add(api, ids[i], Mode::kScripted);
      c.set_scripted_speed(ids[i], o.initial_speed);
    }
  }
  if (!v0_by_controller) {
    // SUMO's vehicle 0 still needs the perturbation: it is scripted during it.
    api.set_speed_mode(ids[0], 0);
  }
  const auto rows = static_cast<std::size_t>(std::llround(o.duration_s / dt)) + 1;
  const auto warm = static_cast<std::size_t>(std::llround(o.warmup_s / dt));
  const auto p0 = static_cast<std::size_t>(std::llround(o.perturb_at_s / dt));
  const auto p1 = p0 + static_cast<std::size_t>(std::llround(o.perturb_s / dt));

  StudyResult res;
  std::vector<VehicleTrace> traces(ids.size());
  for (std::size_t i = 0; i < ids.size(); ++i) {
    traces[i].id = ids[i];
    traces[i].role = !mix.enabled ? (driven ? "controlled" : "sumo") : !equipped[i] ? "human" : driven ? "controlled" : "equipped";
  }
  DetectorCounter detector(sc.detectors.front());
  double perturbed_speed = o.initial_speed;
  const auto start = std::chrono::steady_clock::now();
  for (std::size_t k = 0;; ++k) {
    const double t = static_cast<double>(k) * dt;
    if (k >= p0 && k < p1) {
      perturbed_speed = std::max(0.0, (k == p0 ? api.speed(ids[0]) : perturbed_speed) - o.perturb_decel * dt);
    }
    if (drivers.any()) {
      if (k == warm) {
        for (std::size_t i = 0; i < ids.size(); ++i) {
          if (Controller* c = drivers.of(ids[i])) c->set_mode(ids[i], Mode::kControlled);
        }
      }
      if (v0_by_controller) {
        if (Controller* c0 = drivers.of(ids[0])) {
          if (k == p0) c0->set_mode(ids[0], Mode::kScripted);
          if (k == p1) c0->set_mode(ids[0], Mode::kControlled);
          if (k >= p0 && k < p1) c0->set_scripted_speed(ids[0], perturbed_speed);
        }
      }
      drivers.step(api);
    }
    if (!v0_by_controller) {
      if (k >= p0 && k < p1) api.set_speed(ids[0], perturbed_speed);
      if (k == p1) { api.set_speed(ids[0], -1.0); api.set_speed_mode(ids[0], 31); }
    }
    if (o.common.record) {
      for (std::size_t i = 0; i < ids.size(); ++i) {
        double s = kNaN, vl = kNaN;
        int mode = 3;
        const Controller* c = drivers.of(ids[i]);
        if (c && c->vehicle(ids[i]).mode != Mode::kReleased) {
          const auto& cv = c->vehicle(ids[i]);
          mode = trace_mode(cv.mode);
          if (cv.has_leader) { s = cv.state.s; vl = cv.state.vl; }
        } else {
          if (c) mode = 2;
          const auto lead = api.leader(ids[i], sc.route_length_m);
          if (!lead.id.empty()) { s = lead.gap_minus_min_gap + api.min_gap(ids[i]); vl = api.speed(lead.id); }
        }
        traces[i].push(t, start_x[i] + api.odometer(ids[i]), api.speed(ids[i]), dt, s, vl, mode);
      }
    }
    detector.observe(api, t, 0.0);
    if (k + 1 >= rows) break;
    session.step();
    ++res.steps;
  }
  res.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  res.collisions = session.close();
  const SafetyMetrics safety = safety_metrics(traces, res.collisions, 0.0);
  // Stop-and-go indicator: the spread of speeds across vehicles over the last minute.
  double sum = 0.0, sum2 = 0.0, vmin = std::numeric_limits<double>::infinity();
  std::size_t cnt = 0;
  const double tail_from = std::max(0.0, o.duration_s - 60.0);
  for (const auto& tr : traces) {
    for (std::size_t k = 0; k < tr.t.size(); ++k) {
      if (tr.t[k] < tail_from) continue;
      sum += tr.v[k];
      sum2 += tr.v[k] * tr.v[k];
      vmin = std::min(vmin, tr.v[k]);
      ++cnt;
    }
  }
  const double mean = cnt ? sum / static_cast<double>(cnt) : kNaN;
  nlohmann::json m;
  m["scenario"] = "ring";
  m["backend"] = to_string(so.backend);
  m["model"] = model ? model->kind() : !o.fleet.empty() ? "fleet" : "sumo:" + o.common.type.car_follow_model;
  m["vehicles"] = o.vehicles;
  if (mix.enabled) {
    m["equipped"] = static_cast<std::size_t>(std::count(equipped.begin(), equipped.end(), true));
    m["human_model"] = mix.human_model;
    m["human_sigma"] = mix.sigma;
  }
  m["ring_length_m"] = sc.route_length_m;
  m["envelope_check"] = envelope_check;
  m["dt_s"] = dt;
  m["steps"] = res.steps;
  m["collisions"] = safety.collisions;
  m["collision_events"] = collisions_json(res.collisions);
  m["min_gap_m"] = number_or_null(safety.min_gap_m);
  m["min_ttc_s"] = number_or_null(safety.min_ttc_s);
  m["last_minute"] = {{"mean_speed_mps", number_or_null(mean)},
                      {"speed_std_mps", number_or_null(cnt ? std::sqrt(std::max(0.0, sum2 / cnt - mean * mean)) : kNaN)},
                      {"min_speed_mps", number_or_null(vmin)}};
  m["detector"] = detector.to_json(dt * static_cast<double>(res.steps));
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
