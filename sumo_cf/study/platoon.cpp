#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cmath>
#include <iostream>
#include <limits>
#include <memory>

#include "common/error.h"
#include "control/controller.h"
#include "measure/emissions.h"
#include "measure/metrics.h"
#include "measure/string_stability.h"
#include "study/study.h"

namespace racer::sumo {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::string follower_id(int i) {
  char buf[16];
  std::snprintf(buf, sizeof(buf), "f%02d", i);
  return buf;
}

double rmse(const std::vector<double>& sim, const std::vector<double>& ref, std::size_t from) {
  double sum = 0.0;
  std::size_t n = 0;
  for (std::size_t k = from; k < sim.size() && k < ref.size(); ++k) {
    if (!std::isfinite(sim[k]) || !std::isfinite(ref[k])) continue;
    sum += (sim[k] - ref[k]) * (sim[k] - ref[k]);
    ++n;
  }
  return n ? std::sqrt(sum / static_cast<double>(n)) : kNaN;
}

// Standard deviation of x[from..] (NaN with fewer than 2 finite values).
double speed_std(const std::vector<double>& x, std::size_t from) {
  double sum = 0.0, sum2 = 0.0;
  std::size_t n = 0;
  for (std::size_t k = from; k < x.size(); ++k) {
    if (!std::isfinite(x[k])) continue;
    sum += x[k];
    sum2 += x[k] * x[k];
    ++n;
  }
  if (n < 2) return kNaN;
  const double mean = sum / static_cast<double>(n);
  return std::sqrt(std::max(0.0, sum2 / static_cast<double>(n) - mean * mean));
}

double ratio_or_nan(double num, double den) { return den > 1e-9 ? num / den : kNaN; }

// Where a model's follower starts behind a leader at speed v: at its equilibrium gap (a = 0 with
// r = 0 and every window row the same), so that a steady leader is followed steadily from the first
// step instead of the platoon first closing or opening a gap the rule below chose for it. Bisection
// over the envelope's spacings: a rational model's acceleration does not decrease with s, so one
// sign change is its equilibrium. NaN when the acceleration does not change sign there.
double equilibrium_start_gap(const CarFollowingModel& model, const Envelope& e, double v) {
  StringStabilityOptions so;
  so.s_lo = e.s_min;
  so.s_hi = e.s_max;
  return equilibrium_spacing(model, v, so);
}

// Without a model's equilibrium (SUMO's own drivers, or none in range): a typical ACC setting.
double default_start_gap(double v) { return 2.0 + 1.5 * v; }

}  // namespace

StudyResult run_platoon(const CarFollowingModel* model, const PlatoonOptions& o) {
  const LeaderProfile& prof = o.profile;
  if (o.followers < 1) throw InputError("a platoon needs at least one follower (--vehicles >= 1)");
  if (prof.speed.size() < 2) throw InputError("the leader profile needs at least two rows");
  const double dt = o.common.session.step_length_s;
  if (std::abs(prof.dt - dt) > 1e-9) throw InputError("the leader profile's step differs from the SUMO step");
  const Platoon* ref = prof.reference ? &*prof.reference : nullptr;
  const std::size_t rows = prof.speed.size();
  const auto n = static_cast<std::size_t>(o.followers);
  // Who drives follower i (index i + 1 below): one model for all, or one per follower.
  std::vector<PlatoonOptions::FollowerModel> drivers;
  if (!o.follower_models.empty()) {
    if (o.follower_models.size() != n) {
      throw InputError(std::to_string(o.follower_models.size()) + " follower models for a platoon of " + std::to_string(n) +
                       " followers: give one model per follower, in platoon order");
    }
    drivers = o.follower_models;
  } else if (model) {
    drivers.assign(n, {model, o.common.envelope, ""});
  }
  nlohmann::json envelope_check = nullptr;
  {
    const double v_lo = *std::min_element(prof.speed.begin(), prof.speed.end());
    const double v_hi = *std::max_element(prof.speed.begin(), prof.speed.end());
    if (!o.follower_models.empty()) {
      envelope_check = nlohmann::json::array();
      for (const auto& d : drivers) {
        StudyCommon c = o.common;
        c.envelope = d.envelope;
        envelope_check.push_back(report_envelope_check(check_platoon(*d.model, d.envelope, v_lo, v_hi), c));
      }
    } else if (model) {
      envelope_check = report_envelope_check(check_platoon(*model, o.common.envelope, v_lo, v_hi), o.common);
    }
  }
  const double len = o.common.type.length_m;
  // Mixed traffic: the leader is always scripted; the assignment covers the followers.
  const MixedTraffic& mix = o.common.mixed;
  std::vector<bool> equipped{true};
  for (bool e : mix.assignment(n)) equipped.push_back(e);

  // Initial speeds and gaps: the given gap; else the reference's row 0 where it has that follower;
  // else a model's follower at its equilibrium gap at the leader's initial speed; else the default.
  std::vector<double> v0(n + 1, prof.speed[0]), gap0(n, 0.0);
  std::vector<std::string> gap_rule(n);
  for (std::size_t i = 0; i < n; ++i) {
    const bool in_ref = ref && i < ref->followers();
    if (in_ref) v0[i + 1] = ref->speed[i + 1][0];
    if (o.initial_gap_m > 0) {
      gap0[i] = o.initial_gap_m;
      gap_rule[i] = "given";
    } else if (in_ref) {
      gap0[i] = ref->gap[i][0];
      gap_rule[i] = "reference";
    } else if (!drivers.empty() && equipped[i + 1]) {
      const auto& d = drivers[i];
      gap0[i] = equilibrium_start_gap(*d.model, d.envelope, prof.speed[0]);
      gap_rule[i] = "equilibrium";
      if (!std::isfinite(gap0[i])) {
        gap0[i] = default_start_gap(prof.speed[0]);
        gap_rule[i] = "default";
        char msg[400];
        std::snprintf(msg, sizeof msg,
                      "follower %s: the model (%s) has no equilibrium gap at the leader's initial %.2f m/s within its "
                      "envelope's spacings (%.1f-%.1f m); it starts at 2 m + 1.5 s x speed = %.1f m",
                      follower_id(static_cast<int>(i) + 1).c_str(), d.model->kind().c_str(), prof.speed[0], d.envelope.s_min,
                      d.envelope.s_max, gap0[i]);
        if (o.common.warn) o.common.warn(msg);
        else std::cerr << "racer-sumo: warning: " << msg << "\n";
      }
    } else {
      gap0[i] = default_start_gap(prof.speed[0]);
      gap_rule[i] = "default";
    }
    if (!(gap0[i] > 0.0)) throw InputError("the initial gap must be > 0 m");
  }
  double platoon_length = 0.0;
  for (double g : gap0) platoon_length += g + len;
  double travel = 0.0;
  for (std::size_t k = 1; k < rows; ++k) travel += prof.speed[k] * dt;
  const double x0 = platoon_length + 10.0;  // the leader's front at t = 0

  std::vector<VehiclePlacement> placements;
  std::vector<std::string> ids{"leader"};
  std::vector<double> depart_pos{x0};
  placements.push_back({"leader", 0, x0, v0[0]});
  double x = x0;
  for (std::size_t i = 0; i < n; ++i) {
    x -= len + gap0[i];
    ids.push_back(follower_id(static_cast<int>(i) + 1));
    depart_pos.push_back(x);
    placements.push_back({ids.back(), 0, x, v0[i + 1]});
  }
  StraightSpec road;
  road.length_m = x0 + travel + 200.0;
  road.speed_limit = std::max(40.0, o.common.type.max_speed);
  road.detector_pos_m = x0 + 0.5 * travel;
  const Scenario sc = build_straight(o.common.work_dir / "scenario", road, o.common.type, placements, o.common.netconvert);
  {
    std::vector<std::string> follower_ids(ids.begin() + 1, ids.end());
    apply_mixed_vehicles(sc, o.common.type, mix, follower_ids, std::vector<bool>(equipped.begin() + 1, equipped.end()));
  }

  SessionOptions so = o.common.session;
  so.net_file = sc.net_file;
  so.route_files = {sc.route_file};
  so.additional_files = {sc.additional_file};
  so.work_dir = o.common.work_dir;
  const ControllerOptions co = drivers.empty() ? ControllerOptions{} : controller_options(o.common, so);
  Session session(so);
  SumoBackend& api = session.api();
  session.step();  // inserts everyone at their depart positions: row 0
  if (api.vehicle_ids().size() != ids.size()) {
    throw InputError("SUMO did not insert all " + std::to_string(ids.size()) + " platoon vehicles at t = 0");
  }
  api.set_speed_mode("leader", 0);

  // One controller per distinct model (a homogeneous platoon has one); ctl_of[i] drives vehicle i.
  std::vector<std::unique_ptr<Controller>> ctls;
  std::vector<Controller*> ctl_of(ids.size(), nullptr);
  for (std::size_t i = 1; i < ids.size(); ++i) {
    if (drivers.empty() || !equipped[i]) continue;
    const auto& d = drivers[i - 1];
    Controller* c = nullptr;
    for (std::size_t j = 1; j < i && !c; ++j) {
      if (ctl_of[j] && drivers[j - 1].model == d.model) c = ctl_of[j];
    }
    if (!c) {
      ControllerOptions dco = co;
      dco.envelope = d.envelope;
      ctls.push_back(std::make_unique<Controller>(*d.model, dco));
      c = ctls.back().get();
    }
    c->add(api, ids[i], Mode::kScripted);
    ctl_of[i] = c;
  }
  const auto warmup_rows = static_cast<std::size_t>(std::llround(std::max(0.0, o.warmup_s) / dt));

  StudyResult res;
  std::vector<VehicleTrace> traces(ids.size());
  for (std::size_t i = 0; i < ids.size(); ++i) {
    traces[i].id = ids[i];
    traces[i].role = i == 0 ? "leader"
                     : !mix.enabled ? (ctl_of[i] ? "controlled" : "sumo")
                     : !equipped[i] ? "human"
                     : ctl_of[i] ? "controlled" : "equipped";
  }
  DetectorCounter detector(sc.detectors.front());
  // A follower that drove through its leader (the collision is only warned about) can reach the end
  // of the road first and leave the network; from then on it is neither controlled nor recorded, and
  // the run goes on for the others.
  std::vector<bool> gone(ids.size(), false);
  std::size_t left_road = 0;
  const auto start = std::chrono::steady_clock::now();
  for (std::size_t k = 0;; ++k) {
    const double t = static_cast<double>(k) * dt;
    // Rows [0, warmup_rows) are the warm-up ("true history" of the offline evaluator): the command
    // issued at row k acts at row k+1, so the model's first command is issued at row
    // warmup_rows - 1, exactly where the evaluator's rollout starts (eval/rollout.h).
    for (std::size_t i = 1; i < ids.size(); ++i) {
      if (!ctl_of[i] || gone[i]) continue;
      if (k + 1 == std::max<std::size_t>(warmup_rows, 1)) ctl_of[i]->set_mode(ids[i], Mode::kControlled);
      if (k + 1 < warmup_rows && k + 1 < rows) {
        const bool in_ref = ref && i - 1 < ref->followers();
        ctl_of[i]->set_scripted_speed(ids[i], in_ref ? ref->speed[i][k + 1] : v0[i]);
      }
    }
    for (auto& c : ctls) c->step(api);  // reads row k and commands row k+1
    if (o.common.record) {
      for (std::size_t i = 0; i < ids.size(); ++i) {
        if (gone[i]) continue;
        double s = kNaN, vl = kNaN, v;
        int mode = 3;
        if (i == 0) {
          v = api.speed(ids[0]);
          mode = 0;
        } else if (ctl_of[i]) {
          const auto& cv = ctl_of[i]->vehicle(ids[i]);
          v = cv.state.v;
          mode = trace_mode(cv.mode);
          if (cv.mode == Mode::kReleased) {
            v = api.speed(ids[i]);
            const auto lead = api.leader(ids[i], 1000.0);
            if (!lead.id.empty()) { s = lead.gap_minus_min_gap + api.min_gap(ids[i]); vl = api.speed(lead.id); }
          } else if (cv.has_leader) {
            s = cv.state.s;
            vl = cv.state.vl;
          }
        } else {
          v = api.speed(ids[i]);
          const auto lead = api.leader(ids[i], 1000.0);
          if (!lead.id.empty()) { s = lead.gap_minus_min_gap + api.min_gap(ids[i]); vl = api.speed(lead.id); }
        }
        traces[i].push(t, depart_pos[i] + api.odometer(ids[i]), v, dt, s, vl, mode);
      }
    }
    detector.observe(api, t, o.warmup_s);
    if (k + 1 >= rows) break;
    api.set_speed("leader", prof.speed[k + 1]);
    session.step();
    ++res.steps;
    for (const auto& id : api.arrived_ids()) {
      const auto it = std::find(ids.begin(), ids.end(), id);
      if (it == ids.end()) continue;
      const auto i = static_cast<std::size_t>(it - ids.begin());
      if (gone[i]) continue;
      gone[i] = true;
      ++left_road;
      if (ctl_of[i]) ctl_of[i]->remove(id);
      ctl_of[i] = nullptr;
      if (o.common.warn) o.common.warn("vehicle '" + id + "' left the road at t = " + std::to_string(t + dt) + " s");
    }
    if (gone[0]) break;  // the leader's profile is over
  }
  res.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  res.collisions = session.close();

  const SafetyMetrics safety = safety_metrics(traces, res.collisions, 0.0);
  nlohmann::json m;
  m["scenario"] = "platoon";
  m["backend"] = to_string(so.backend);
  if (!o.follower_models.empty()) {
    m["model"] = "per follower";
    m["follower_models"] = nlohmann::json::array();
    for (const auto& d : drivers) m["follower_models"].push_back({{"kind", d.model->kind()}, {"file", d.source}});
  } else {
    m["model"] = model ? model->kind() : "sumo:" + o.common.type.car_follow_model;
  }
  m["leader"] = prof.source;
  m["vehicles_left_road"] = left_road;
  m["followers"] = o.followers;
  if (mix.enabled) {
    m["equipped"] = static_cast<std::size_t>(std::count(equipped.begin() + 1, equipped.end(), true));
    m["human_model"] = mix.human_model;
    m["human_sigma"] = mix.sigma;
  }
  m["dt_s"] = dt;
  m["steps"] = res.steps;
  m["duration_s"] = dt * static_cast<double>(res.steps);
  m["warmup_s"] = o.warmup_s;
  // Where each follower started (bumper to bumper) and by which rule: given (--initial-gap), the
  // reference's row 0, the model's equilibrium at the leader's initial speed, or 2 m + 1.5 s x speed.
  m["start"] = {{"leader_speed_mps", prof.speed[0]}, {"gaps_m", gap0}, {"gap_rules", gap_rule}};
  m["collisions"] = safety.collisions;
  m["collision_events"] = collisions_json(res.collisions);
  m["min_gap_m"] = number_or_null(safety.min_gap_m);
  m["min_ttc_s"] = number_or_null(safety.min_ttc_s);
  if (o.common.record) m["amplification"] = amplification_json(traces, o.warmup_s);
  m["detector"] = detector.to_json(dt * static_cast<double>(res.steps) - o.warmup_s);
  std::vector<const Controller*> all;
  for (const auto& c : ctls) all.push_back(c.get());
  m.update(all.empty() ? no_controller_metrics() : Controller::metrics_json(all));
  m["envelope"] = o.common.envelope.to_json();
  m["envelope_check"] = envelope_check;
  m["wall_time_s"] = res.wall_s;
  m["steps_per_s"] = res.wall_s > 0 ? static_cast<double>(res.steps) / res.wall_s : 0.0;
  res.vehicles_csv = vehicles_csv(add_fuel_metrics(m, session, trace_roles(traces)));
  if (ref && o.common.record) {
    // Per follower against the measured one, over the rows after the warm-up: the error, and the
    // link's amplification (speed std over its leader's) measured and simulated on the same rows.
    nlohmann::json rm = nlohmann::json::array();
    for (std::size_t i = 0; i < n && i < ref->followers(); ++i) {
      const double measured = ratio_or_nan(speed_std(ref->speed[i + 1], warmup_rows), speed_std(ref->speed[i], warmup_rows));
      const double simulated = ratio_or_nan(speed_std(traces[i + 1].v, warmup_rows), speed_std(traces[i].v, warmup_rows));
      rm.push_back({{"vehicle", ids[i + 1]},
                    {"model", drivers.empty() ? nlohmann::json(nullptr) : nlohmann::json(drivers[i].model->kind())},
                    {"speed_rmse_mps", number_or_null(rmse(traces[i + 1].v, ref->speed[i + 1], warmup_rows))},
                    {"gap_rmse_m", number_or_null(rmse(traces[i + 1].s, ref->gap[i], warmup_rows))},
                    {"amplification_measured", number_or_null(measured)},
                    {"amplification_simulated", number_or_null(simulated)}});
    }
    m["replay"] = rm;
    m["replay_from_row"] = warmup_rows;
  }
  res.metrics = std::move(m);
  res.traces = std::move(traces);
  return res;
}

}  // namespace racer::sumo
