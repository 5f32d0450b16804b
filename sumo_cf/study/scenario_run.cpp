#include "study/scenario_run.h"

#include <time.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <limits>
#include <set>
#include <sstream>
#include <unordered_map>

#include <pugixml.hpp>

#include "common/error.h"
#include "control/controller.h"
#include "control/safety.h"
#include "measure/emissions.h"
#include "measure/envelope_check.h"
#include "measure/metrics.h"
#include "runtime/model_file.h"
#include "sim/user_scenario.h"
#include "sim/xml.h"
#include "study/fleet_driver.h"
#include "study/mixed.h"

namespace racer::sumo {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::string fmt(double x, int digits = 1) {
  char buf[48];
  std::snprintf(buf, sizeof(buf), "%.*f", digits, x);
  return buf;
}


double process_cpu_s() {
  timespec ts{};
  ::clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

// A user's <vType> element as racer read it (empty for SUMO's default types, which no file writes).
pugi::xml_node user_vtype(const UserScenario& sc, const std::string& type, pugi::xml_document& holder) {
  const auto it = sc.vtypes.find(type);
  if (it == sc.vtypes.end() || it->second.element_xml.empty() || !holder.load_string(it->second.element_xml.c_str())) {
    return pugi::xml_node();
  }
  return holder.document_element();
}

// The gridlock rule (ScenarioRunOptions::gridlock_s): every kGridlockCheckS, whether anything
// moved, departed or arrived since the last check; stuck() once nothing has for gridlock_s.
class GridlockWatch {
 public:
  explicit GridlockWatch(double gridlock_s) : gridlock_s_(gridlock_s) {}
  bool stuck(SumoBackend& api, double t, std::size_t departed, std::size_t arrived) {
    if (gridlock_s_ <= 0.0 || t < next_check_ - 1e-9) return false;
    if (last_motion_ < 0.0 || departed != departed_ || arrived != arrived_ || !api.network_stuck(kGridlockSpeed)) last_motion_ = t;
    departed_ = departed;
    arrived_ = arrived;
    next_check_ = t + kGridlockCheckS;
    return t - last_motion_ >= gridlock_s_ - 1e-9;
  }
  double last_motion() const { return last_motion_; }

 private:
  double gridlock_s_;
  double last_motion_ = -1.0, next_check_ = -1.0;  // (the first check sets them)
  std::size_t departed_ = 0, arrived_ = 0;
};

// The vType SUMO's ACC drives in a penetration sweep: the source type's own element (or SUMO's
// defaults for a type the scenario does not write out) with another id and carFollowModel="ACC".
void append_sumo_acc_type(pugi::xml_node parent, const UserScenario& sc, const std::string& from_type, const std::string& id) {
  pugi::xml_document holder;
  const pugi::xml_node src = user_vtype(sc, from_type, holder);
  pugi::xml_node t = src ? parent.append_copy(src) : parent.append_child("vType");
  set_attr(t, "id", id);
  set_attr(t, "carFollowModel", "ACC");
  // Nested car-following definitions (the old <carFollowing-Krauss .../> form) belong to the source model.
  for (pugi::xml_node c = t.first_child(); c;) {
    pugi::xml_node next = c.next_sibling();
    if (std::string(c.name()).rfind("carFollowing-", 0) == 0) t.remove_child(c);
    c = next;
  }
  t.remove_attribute("probability");
}

// What the run says to its user (the caller's warn and note; stderr by default), each warning
// also kept for metrics["warnings"], so whoever reads the metrics later sees what the terminal said.
struct RunMessages {
  std::function<void(const std::string&)> warn, note;
  std::vector<std::string> warnings;

  explicit RunMessages(const ScenarioRunOptions& o)
      : warn(o.warn ? o.warn : [](const std::string& m) { std::cerr << "racer-sumo: warning: " << m << "\n"; }),
        note(o.note ? o.note : [](const std::string& m) { std::cerr << "racer-sumo: " << m << "\n"; }) {}
  void warn_and_keep(const std::string& m) {
    warnings.push_back(m);
    warn(m);
  }
};

// ---------------------------------------------------------------------------------------------
// read: the user's scenario and the options, checked against each other.

// What the read stage settled: the scenario as racer read it, who drives whom in it, at which
// step and until when. Fixed from here on: the later stages only read it.
struct RunPlan {
  UserScenario sc;
  bool penetration = false;  // --share: a share of from_type's departing vehicles is switched to a target
  // The penetration targets (fleet entries of types the scenario does not define): one, or one per
  // make of a --fleet catalog; an equipped vehicle goes to targets[make_draw(id, seed, target_weights)].
  std::vector<std::size_t> targets;
  std::vector<double> target_weights;
  std::set<std::string> target_types;
  bool is_target(const std::string& type) const { return target_types.count(type) > 0; }
  std::map<std::string, std::size_t> fleet_of_type;  // vType -> fleet index (direct mappings, members resolved)
  double dt = 0.0;
  std::string step_note;  // how dt was chosen (metrics["step_length_note"])
  double end = -1.0;      // --end, else the configuration's end; < 0: none
  std::vector<nlohmann::json> envelope_checks;  // per fleet entry (null: SUMO's ACC drives it)
};

// Who drives whom, checked against the scenario before anything runs, so a wrong --control is an
// InputError naming the scenario's types instead of a run that drives nobody.
void resolve_drivers(const ScenarioRunOptions& o, RunPlan& plan) {
  const UserScenario& sc = plan.sc;
  std::set<std::string> seen_names;
  for (std::size_t i = 0; i < o.fleet.size(); ++i) {
    const FleetEntry& f = o.fleet[i];
    if (!seen_names.insert(f.type).second) throw InputError("--control " + f.type + " is given twice");
    // A make is always a new type (a copy of --from-type): one whose id the scenario also defines
    // would otherwise silently drive every vehicle of that type and drop out of the make draw.
    if (!f.make.empty() && sc.defines(f.type)) {
      throw InputError("--fleet: the make '" + f.make + "' has the id of a vType or vTypeDistribution this scenario defines (" +
                           sc.config.string() + "); rename the catalog group or give it weight 0 with --fleet-weights");
    }
    if (sc.defines(f.type)) {
      if (!f.model) throw InputError("SUMO's ACC can only drive a penetration target, not the scenario's type '" + f.type + "'");
      for (const auto& m : sc.member_types(f.type)) {
        if (!plan.fleet_of_type.emplace(m, i).second) {
          throw InputError("--control " + f.type + ": vType '" + m + "' is already driven by another --control");
        }
      }
      continue;
    }
    if (!plan.penetration) {
      if (!f.make.empty()) throw InputError("--fleet: a fleet of makes is a penetration run: add --share P --from-type T");
      throw InputError(sc.config.string(), 0, "", "--control " + f.type + ": no route or additional file of this scenario defines a vType or vTypeDistribution '" +
                                                      f.type + "' (defined: " + sc.defined_types_text() +
                                                      "); to drive a share of a type's vehicles with a new type, add --share P --from-type T");
    }
    if (!plan.targets.empty()) {
      const FleetEntry& first = o.fleet[plan.targets.front()];
      // Several new types only as the makes of one catalog: anything else has no rule for who goes where.
      if (first.make.empty() && f.make.empty()) {
        throw InputError("--share switches vehicles to one new type; both '" + first.type + "' and '" + f.type +
                         "' are not types of the scenario (several makes: --fleet CATALOG)");
      }
      if (first.make.empty() || f.make.empty()) {
        throw InputError("--fleet gives the penetration targets (one per make): --control " + (first.make.empty() ? first.type : f.type) +
                         " names another new type; leave it out (--control may still drive a type the scenario defines)");
      }
    }
    if (!is_valid_sumo_id(f.type)) {
      throw InputError("--control " + f.type + ": not a valid SUMO vType id (no spaces, nor any of | \\ ' \" ; , < > &)");
    }
    plan.targets.push_back(i);
    plan.target_weights.push_back(f.make.empty() ? 1.0 : f.weight);
    plan.target_types.insert(f.type);
  }
  if (plan.penetration) {
    if (plan.targets.empty()) throw InputError("--share P --from-type T needs a --control NAME=MODEL whose NAME is not a type of the scenario (the new type), or --fleet CATALOG");
    if (!sc.defines(o.from_type)) {
      throw InputError(sc.config.string(), 0, "", "--from-type " + o.from_type + ": the scenario defines no such vType (defined: " + sc.defined_types_text() + ")");
    }
    if (sc.is_distribution(o.from_type)) {
      throw InputError("--from-type " + o.from_type + " is a vTypeDistribution; name one of its vTypes (" +
                       [&] { std::string s; for (const auto& m : sc.member_types(o.from_type)) s += (s.empty() ? "" : ", ") + m; return s; }() + ")");
    }
    if (plan.fleet_of_type.count(o.from_type)) throw InputError("--from-type " + o.from_type + " is also driven by a --control of its own");
    check_make_weights(plan.target_weights);  // (make_draw's check, here before SUMO starts)
  }
}

// The step length (scenario_run.h: the models' data step unless the caller forces one), with a
// note of how it was chosen and a warning per model it does not fit: a model stepped at another
// step than it learned from sees its window stretched.
void choose_step_length(const ScenarioRunOptions& o, RunPlan& plan, RunMessages& messages) {
  const UserScenario& sc = plan.sc;
  double model_step = 0.0;
  for (const auto& f : o.fleet) {
    if (!f.model) continue;
    if (model_step > 0.0 && std::abs(model_step - f.data_step_s) > 1e-9 && !(o.step_length_s > 0.0)) {
      throw InputError("the fleet's models were trained at different steps (" + fmt(model_step, 3) + " s and " + fmt(f.data_step_s, 3) +
                       " s); give --step-length to choose one");
    }
    model_step = f.data_step_s;
  }
  double& dt = plan.dt;
  std::string& step_note = plan.step_note;
  dt = sc.step_length_s;
  if (o.step_length_s > 0.0) {
    dt = o.step_length_s;
    step_note = "the run uses the step length given, " + fmt(dt, 3) + " s";
    for (const auto& f : o.fleet) {
      if (f.model && std::abs(f.data_step_s - dt) > 1e-9) {
        messages.warn_and_keep("model " + f.source + " learned from data at " + fmt(f.data_step_s, 3) + " s steps, the run steps " + fmt(dt, 3) +
                               " s: its window then spans " + fmt(dt / f.data_step_s, 2) + "x the time it learned from");
      }
    }
  } else if (model_step > 0.0) {
    dt = model_step;
    step_note = std::abs(dt - sc.step_length_s) > 1e-9
                    ? "the scenario steps " + fmt(sc.step_length_s, 3) + " s" + (sc.step_length_set ? "" : " (SUMO's default)") +
                          "; racer runs it at the models' data step, " + fmt(dt, 3) + " s (--step-length " +
                          fmt(sc.step_length_s, 3) + " forces the scenario's)"
                    : "the run uses the scenario's step, " + fmt(dt, 3) + " s, which is the models' data step";
  } else {
    step_note = "the run uses the scenario's step, " + fmt(dt, 3) + " s";
  }
  for (const auto& f : o.fleet) {
    if (f.model && !f.data_step_known) {
      messages.note("model " + f.source + " records no data step; racer assumes 0.1 s (the step of racer's data)");
    }
  }
  // SUMO steps in whole milliseconds (SUMOTime): a data step measured from timestamps (0.09999999999999999)
  // is run as 0.1 s, so the controllers integrate with the step SUMO applies, which is also what a
  // script's traci.simulation.getDeltaT() reads (racer.sumo.Controller's step).
  dt = std::round(dt * 1000.0) / 1000.0;
  if (!(dt > 0.0)) throw InputError("the simulation step must be at least SUMO's resolution, 1 ms");
  messages.note(step_note);
}

// The fastest lane, at the driven type's desired speed, against each model's training envelope
// (measure/envelope_check.h, as every study checks its equilibria): a model asked to drive where it
// never learned is warned about before the run, not found out from its numbers after.
void check_envelopes(const ScenarioRunOptions& o, RunPlan& plan, RunMessages& messages) {
  const UserScenario& sc = plan.sc;
  plan.envelope_checks.resize(o.fleet.size());
  for (std::size_t i = 0; i < o.fleet.size(); ++i) {
    const FleetEntry& f = o.fleet[i];
    if (!f.model) continue;
    const std::vector<std::string> types = plan.is_target(f.type) ? std::vector<std::string>{o.from_type} : sc.member_types(f.type);
    // The fastest of the driven types: the lane's limit times its speedFactor, at most its maxSpeed.
    double desired = 0.0, factor = 1.0;
    for (const auto& t : types) {
      const auto it = sc.vtypes.find(t);
      const double k = it == sc.vtypes.end() ? 1.0 : it->second.speed_factor;
      const double v = std::min(sc.max_speed_limit_mps * k, it == sc.vtypes.end() ? 1e9 : it->second.max_speed);
      if (v > desired) {
        desired = v;
        factor = k;
      }
    }
    const std::string where = "this scenario's fastest lane (edge '" + sc.fastest_edge + "', " + fmt(sc.max_speed_limit_mps) +
                              " m/s) at the desired speed of '" + f.type + "' (speedFactor " + fmt(factor, 2) + ", maxSpeed included)";
    const EnvelopeCheck check = check_speeds(*f.model, f.envelope, {{where, desired}});
    plan.envelope_checks[i] = check.to_json();
    for (const auto& problem : check.problems(o.safety.on())) {
      std::string m = "model " + f.source + ": " + problem;
      if (problem.find("trained v") == std::string::npos) {
        m += " (it was trained on v " + fmt(f.envelope.v_min) + "-" + fmt(f.envelope.v_max) + " m/s, s " + fmt(f.envelope.s_min) +
             "-" + fmt(f.envelope.s_max) + " m)";
      }
      if (f.envelope.v_max < 20.0) m += "; a model trained on an OpenACC dynamic run (16-18 m/s at most) says nothing about a motorway";
      messages.warn_and_keep(m);
    }
  }
}

// The read stage: the options checked against the user's scenario before the session starts, so a
// wrong --control, --share or --from-type costs an error message, not a run.
RunPlan read_run(const ScenarioRunOptions& o, RunMessages& messages) {
  if (o.share >= 0.0 && !(o.share <= 1.0)) throw InputError("--share must be within [0, 1] (got " + fmt(o.share, 3) + ")");
  if (o.share < 0.0 && !o.from_type.empty()) throw InputError("--from-type needs --share P (the fraction of its vehicles to switch)");
  if (o.share >= 0.0 && o.from_type.empty()) throw InputError("--share needs --from-type T (the vType whose vehicles are switched)");
  UserScenarioOptions uo;
  uo.sumo_binary = o.session.sumo_binary;
  uo.work_dir = o.work_dir;
  RunPlan plan;
  plan.sc = read_user_scenario(o.sumocfg, uo);
  plan.penetration = o.share >= 0.0;
  resolve_drivers(o, plan);
  choose_step_length(o, plan, messages);
  check_envelopes(o, plan, messages);
  plan.end = o.end_s > 0.0 ? o.end_s : plan.sc.end_s;
  return plan;
}

// ---------------------------------------------------------------------------------------------
// prepare: racer's vTypes, the session, the controllers.

// What the loop drives: SUMO running the derived scenario, and a Controller per fleet model.
struct PreparedRun {
  std::vector<FleetRuntime> fleet;   // o.fleet's order
  std::unique_ptr<Session> session;  // (a Session does not move; declared after fleet, it ends first)
};

// racer's own vTypes, added to the derived scenario as one additional file: SUMO's ACC of a sweep,
// and with the safety layer each driven type's guard. Returns, per fleet entry, own vType -> guard.
std::vector<std::map<std::string, std::string>> add_racer_vtypes(const ScenarioRunOptions& o, const RunPlan& plan,
                                                                 RunMessages& messages) {
  const UserScenario& sc = plan.sc;
  const double dt = plan.dt;
  pugi::xml_document racer_types;
  auto racer_root = racer_types.append_child("additional");
  std::vector<std::map<std::string, std::string>> guards(o.fleet.size());  // per entry: own vType -> guard
  for (std::size_t i = 0; i < o.fleet.size(); ++i) {
    const FleetEntry& f = o.fleet[i];
    if (!f.model) {
      append_sumo_acc_type(racer_root, sc, o.from_type, f.type);
      continue;
    }
    for (const auto& t : plan.is_target(f.type) ? std::vector<std::string>{f.type} : sc.member_types(f.type)) {
      pugi::xml_document holder;
      const pugi::xml_node element = user_vtype(sc, plan.is_target(t) ? o.from_type : t, holder);
      const double action_s = element.attribute("actionStepLength").as_double(0.0);
      if (action_s > dt + 1e-9) {
        messages.note("vType '" + t + "' decides every " + fmt(action_s, 2) + " s (actionStepLength): racer commands its cars every " +
                      fmt(dt, 2) + " s step" + (o.safety.on() ? " and their guard decides every step too (SUMO bounds only at action steps)" : "") +
                      "; SUMO's own model of it (after a hand-over) keeps the " + fmt(action_s, 2) +
                      " s, and SUMO switches the whole run to the ballistic update for it");
      }
      if (!o.safety.on()) continue;
      std::string guard = t + "_guard";
      while (sc.defines(guard)) guard += "_racer";
      append_guard_vtype(racer_root, guard, element, o.safety, dt);
      guards[i][t] = guard;
    }
  }
  if (racer_root.first_child()) {
    const auto file = std::filesystem::absolute(o.work_dir) / "scenario" / "racer_vtypes.add.xml";
    save_xml(racer_types, file);
    add_additional_file(sc, file);
  }
  return guards;
}

// SUMO's options for the derived scenario: the configuration names every input, racer sets the
// step, the seed and the end, and SUMO's outputs go where the scenario reader redirected them.
SessionOptions session_options(const ScenarioRunOptions& o, const RunPlan& plan) {
  const UserScenario& sc = plan.sc;
  SessionOptions so = o.session;
  so.config_file = sc.derived;
  so.net_file.clear();
  so.route_files.clear();
  so.additional_files.clear();
  so.work_dir = std::filesystem::absolute(o.work_dir);
  so.step_length_s = plan.dt;
  so.set_seed = o.sumo_seed_set;  // SUMO's seed: o.session.seed
  so.collision_file = sc.collision_file;
  so.tripinfo_file = sc.tripinfo_file;
  so.log_file = sc.log_file;
  if (o.end_s > 0.0) so.extra_args.insert(so.extra_args.end(), {"--end", xml_number(o.end_s)});
  so.keep_configured_teleports = o.keep_configured_teleports;
  return so;
}

// The prepare stage: everything the loop needs that the plan does not decide, in the order SUMO
// needs it (racer's vTypes are in the derived scenario before SUMO reads it; the penetration
// target's type is copied once SUMO runs).
PreparedRun prepare_run(const ScenarioRunOptions& o, const RunPlan& plan, RunMessages& messages) {
  PreparedRun run;
  run.fleet.resize(o.fleet.size());
  for (std::size_t i = 0; i < o.fleet.size(); ++i) run.fleet[i].entry = o.fleet[i];
  const auto guards = add_racer_vtypes(o, plan, messages);
  run.session = std::make_unique<Session>(session_options(o, plan));
  SumoBackend& api = run.session->api();
  api.set_subscriptions(o.subscriptions);
  for (std::size_t i = 0; i < run.fleet.size(); ++i) {
    FleetRuntime& f = run.fleet[i];
    if (plan.is_target(f.entry.type) && f.entry.model) api.copy_type(o.from_type, f.entry.type);
    if (!f.entry.model) continue;
    ControllerOptions co;
    co.dt = plan.dt;
    co.envelope = f.entry.envelope;
    co.warn = messages.warn;
    co.safety = o.safety;
    co.read_signals = plan.sc.traffic_lights > 0;
    co.set_speed_from_road = o.set_speed_from_road;
    co.guard_types = guards[i];
    co.threads = o.threads;
    f.controller = std::make_unique<Controller>(*f.entry.model, co);
  }
  return run;
}

// ---------------------------------------------------------------------------------------------
// loop: the steps.

// What the loop hands the report: the driver (what it counted) and how the run ended.
struct RunState {
  ScenarioRunResult result;  // steps and traces; wall and CPU time once the loop ends
  std::unique_ptr<FleetDriver> driver;
  std::string ended_by;    // end | no_vehicles_left | gridlock
  std::vector<CollisionEvent> collisions;  // what SUMO logged, once the session has closed
};

// Who the loop drives, as the driver needs it (the read stage decided it).
DriverPlan driver_plan(const ScenarioRunOptions& o, const RunPlan& plan) {
  DriverPlan d;
  d.fleet_of_type = plan.fleet_of_type;
  d.penetration = plan.penetration;
  d.share = o.share;
  d.from_type = o.from_type;
  d.seed = o.seed;
  d.targets = plan.targets;
  d.target_weights = plan.target_weights;
  d.record_trajectories = o.record_trajectories;
  d.dt = plan.dt;
  return d;
}

// The loop stage: SUMO steps, racer's controllers drive their cars (FleetDriver), until the
// configured end, no vehicle left to come, or the gridlock rule; then the session closes (its
// outputs are read).
RunState run_loop(const ScenarioRunOptions& o, const RunPlan& plan, PreparedRun& run, RunMessages& messages) {
  Session& session = *run.session;
  SumoBackend& api = session.api();
  const double end = plan.end;
  RunState state;
  state.driver = std::make_unique<FleetDriver>(driver_plan(o, plan), run.fleet);
  FleetDriver& driver = *state.driver;
  state.ended_by = end >= 0.0 ? "end" : "no_vehicles_left";
  GridlockWatch gridlock(o.gridlock_s);
  const auto start = std::chrono::steady_clock::now();
  const double cpu_start = process_cpu_s();
  for (;;) {
    session.step();
    driver.after_step(api);
    const double t = api.time();
    const DriverRecord& r = driver.record();
    if (o.progress && r.steps % 500 == 0) o.progress(t, end);
    if (end >= 0.0 ? t >= end - 1e-9 : api.min_expected_vehicles() == 0) break;
    if (gridlock.stuck(api, t, r.departed, r.arrived)) {
      state.ended_by = "gridlock";
      messages.warn_and_keep("gridlock at t = " + fmt(t) + " s: no vehicle has moved, departed or arrived since t = " +
                             fmt(gridlock.last_motion()) + " s (--gridlock " + fmt(o.gridlock_s) +
                             " s); the run ends here and its metrics cover the time until now");
      break;
    }
  }
  ScenarioRunResult& res = state.result;
  res.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  res.cpu_s = process_cpu_s() - cpu_start;
  driver.finish();
  res.steps = driver.record().steps;
  res.traces = std::move(driver.record().traces);
  state.collisions = session.close();
  return state;
}

// ---------------------------------------------------------------------------------------------
// report: the metrics and the per-vehicle CSV.

// Traffic after the warm-up, from the trips: arrivals per hour (and the best 60 s window), the
// distance-weighted mean speed, the share of time stopped and stops per vehicle.
nlohmann::json traffic_json(const ScenarioRunOptions& o, const RunPlan& plan, std::size_t steps, const std::vector<VehicleFuel>& fuel) {
  std::vector<double> arrivals;
  double dist = 0.0, time = 0.0, waiting = 0.0, stops = 0.0;
  std::size_t trips = 0;
  for (const auto& fv : fuel) {
    if (fv.arrived && fv.arrival_s >= o.warmup_s) arrivals.push_back(fv.arrival_s);
    if (fv.depart_s < o.warmup_s) continue;
    ++trips;
    dist += fv.distance_m;
    time += fv.travel_time_s;
    waiting += fv.waiting_time_s;
    stops += fv.stops;
  }
  std::sort(arrivals.begin(), arrivals.end());
  const double t_end = plan.sc.begin_s + plan.dt * static_cast<double>(steps);
  const double observed = t_end - std::max(o.warmup_s, plan.sc.begin_s);
  std::size_t best = 0, lo = 0;
  for (std::size_t hi = 0; hi < arrivals.size(); ++hi) {
    while (arrivals[hi] - arrivals[lo] >= 60.0) ++lo;
    best = std::max(best, hi - lo + 1);
  }
  return {{"from_s", o.warmup_s},
          {"throughput_veh_h", number_or_null(observed > 0 ? 3600.0 * static_cast<double>(arrivals.size()) / observed : kNaN)},
          {"max_flow_veh_h", number_or_null(observed >= 60.0 ? 60.0 * static_cast<double>(best) : kNaN)},
          {"mean_speed_mps", number_or_null(time > 0 ? dist / time : kNaN)},
          {"stop_share", number_or_null(time > 0 ? waiting / time : kNaN)},
          {"stops_per_vehicle", number_or_null(trips ? stops / static_cast<double>(trips) : kNaN)},
          {"trips", trips}};
}

// Per-vehicle summary: the trip and fuel columns every study writes, then who drove and racer's numbers.
std::string vehicles_csv(const std::vector<VehicleFuel>& fuel, const std::unordered_map<std::string, RunVehicle>& vehicles) {
  std::ostringstream csv;
  csv << fuel_csv_header()
      << ",departed_type,model,make,control_from_s,control_to_s,controlled_steps,free_road_steps,leader_changes,hard_brakes,min_gap_m,"
         "min_ttc_s,min_accel_mps2\n";
  auto num = [](double x, int digits) { return std::isfinite(x) ? fmt(x, digits) : std::string(); };
  for (VehicleFuel fv : fuel) {
    const auto it = vehicles.find(fv.id);
    const RunVehicle* v = it == vehicles.end() ? nullptr : &it->second;
    if (v) fv.vtype = v->vtype;  // its own type, not the safety guard it may have arrived as
    csv << fuel_csv_fields(fv) << "," << (v ? v->departed_type : "") << "," << (v ? v->model : "") << "," << (v ? v->make : "");
    if (v && v->controlled) {
      csv << "," << num(v->stats.first_time_s, 2) << "," << num(v->stats.last_time_s, 2) << "," << v->stats.steps << ","
          << v->stats.free_road_steps << "," << v->stats.leader_changes << "," << v->stats.hard_brakes
          << "," << num(v->stats.min_gap_m, 3) << "," << num(v->stats.min_ttc_s, 3) << "," << num(v->stats.min_accel_mps2, 3);
    } else {
      csv << ",,,,,,,,,";
    }
    csv << "\n";
  }
  return csv.str();
}

// The report stage: the run's metrics (what racer decided, what its controllers and SUMO counted,
// fuel and traffic from SUMO's trips) and the per-vehicle CSV, once SUMO's outputs are closed.
ScenarioRunResult report_run(const ScenarioRunOptions& o, const RunPlan& plan, const PreparedRun& run, RunState state,
                             RunMessages& messages) {
  const UserScenario& sc = plan.sc;
  const Session& session = *run.session;
  const auto& fleet = run.fleet;
  const double dt = plan.dt;
  ScenarioRunResult res = std::move(state.result);
  const DriverRecord& driven = state.driver->record();
  const auto& vehicles = driven.vehicles;
  // The controlled vehicles, the driver layer over the fleet and the departures (fleet_driver.h).
  nlohmann::json m = driven_json(*state.driver);
  m["scenario"] = "run";
  m["sumocfg"] = sc.config.string();
  m["derived_config"] = sc.derived.string();
  // SUMO's command line without the binary: the same SUMO, started from a user's own TraCI script
  // (racer.sumo.Controller), runs the same simulation.
  m["sumo_args"] = session.command_line();
  m["backend"] = to_string(o.session.backend);
  m["dt_s"] = dt;
  m["scenario_step_length_s"] = sc.step_length_s;
  m["step_length_note"] = plan.step_note;
  m["begin_s"] = sc.begin_s;
  m["max_speed_limit_mps"] = sc.max_speed_limit_mps;
  m["fastest_edge"] = sc.fastest_edge;
  m["traffic_lights"] = sc.traffic_lights;  // (0: racer's cars read no signal, there is none)
  m["end_s"] = number_or_null(plan.end);
  m["ended_by"] = state.ended_by;  // end | no_vehicles_left | gridlock
  m["time_to_teleport"] = o.keep_configured_teleports ? "configured" : "off";
  m["duration_s"] = dt * static_cast<double>(res.steps);
  m["wall_time_s"] = res.wall_s;
  m["steps_per_s"] = res.wall_s > 0 ? static_cast<double>(res.steps) / res.wall_s : 0.0;
  // CPU time of this process over the loop (libsumo runs in it): on a shared machine a steadier
  // measure of the cost than the wall clock.
  m["cpu_time_s"] = res.cpu_s;
  m["sumo_seed"] = o.sumo_seed_set ? nlohmann::json(o.session.seed) : nlohmann::json("the configuration's");
  if (plan.penetration) m["penetration"] = penetration_json(*state.driver);
  std::set<std::string> controlled_ids;
  for (const auto& [id, v] : vehicles) {
    if (v.controlled) controlled_ids.insert(id);
  }
  std::size_t involving = 0;
  for (const auto& c : state.collisions) {
    if (controlled_ids.count(c.collider) || controlled_ids.count(c.victim)) ++involving;
  }
  m["collisions"] = state.collisions.size();
  m["collisions_involving_controlled"] = involving;
  nlohmann::json events = collisions_json(state.collisions);
  if (events.size() > 100) events.erase(events.begin() + 100, events.end());
  m["collision_events"] = events;  // the first 100
  const auto role_of = [&](const std::string& id) {
    const auto it = vehicles.find(id);
    return it == vehicles.end() ? std::string("human") : it->second.role;
  };
  const auto fuel = vehicle_fuel(session.trips(), session.emission_classes(), session.fuel_in_ml(), role_of, session.vehicle_classes());
  // Per fleet entry (a make of --fleet, or a --control's type): the collisions its vehicles were
  // in (a collision of two of its own counts once) and the fuel of its vehicles' trips.
  const auto entry_of = [&](const std::string& id) {
    const auto it = vehicles.find(id);
    return it == vehicles.end() ? static_cast<std::size_t>(-1) : it->second.fleet_index;
  };
  const auto entry_outputs = entry_outputs_json(fleet.size(), entry_of, state.collisions, fuel, session.emission_classes());
  nlohmann::json fleet_json = nlohmann::json::array();
  for (const auto& f : fleet) {
    const auto i = static_cast<std::size_t>(&f - fleet.data());
    nlohmann::json e = fleet_entry_json(f);
    e.update(entry_outputs[i]);
    if (!plan.envelope_checks[i].is_null()) e["envelope_check"] = plan.envelope_checks[i];
    fleet_json.push_back(e);
  }
  m["fleet"] = fleet_json;
  m["safety"] = to_string(o.safety.mode);
  m["set_speed"] = o.set_speed_from_road ? "road" : "model";
  m["fuel"] = fuel_json(fuel, session.emission_classes());
  m["traffic"] = traffic_json(o, plan, res.steps, fuel);
  m["trip_records"] = session.trips().size();
  nlohmann::json outputs = nlohmann::json::array();
  for (const auto& out : sc.outputs) outputs.push_back({{"what", out.what}, {"original", out.original.string()}, {"written", out.redirected.string()}});
  m["outputs"] = outputs;

  // Types the fleet names that never departed: said after the run, when it is known.
  for (const auto& f : fleet) {
    if (f.departed > 0) continue;
    std::string m2 = plan.is_target(f.entry.type)
                         ? "no vehicle of type '" + o.from_type + "' was switched to '" + f.entry.type + "' (" + std::to_string(driven.candidates) +
                               " departed with --share " + fmt(o.share, 3) + ")"
                         : "--control " + f.entry.type + ": the scenario defines this type, but no vehicle of it departed during the run";
    messages.warn_and_keep(m2);
  }
  m["warnings"] = messages.warnings;

  res.vehicles_csv = vehicles_csv(fuel, vehicles);
  res.metrics = std::move(m);
  return res;
}

}  // namespace

// Four stages, each handing its state to the next: read decides who drives whom (and refuses bad
// input before the session starts), prepare starts what the loop drives, the loop steps it, and
// report turns what it counted into the metrics and the per-vehicle CSV.
ScenarioRunResult run_scenario(const ScenarioRunOptions& o) {
  RunMessages messages(o);
  const RunPlan plan = read_run(o, messages);
  PreparedRun run = prepare_run(o, plan, messages);
  RunState state = run_loop(o, plan, run, messages);
  return report_run(o, plan, run, std::move(state), messages);
}

}  // namespace racer::sumo
