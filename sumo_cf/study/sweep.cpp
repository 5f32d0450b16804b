#include "study/sweep.h"

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <memory>

#include "common/atomic_file.h"
#include "common/error.h"
#include "measure/run_metrics.h"
#include "runtime/model_file.h"
#include "study/fleet_catalog.h"
#include "study/scenario_run.h"

namespace racer::sumo {

namespace {

// A fleet's makes, each at the sweep's step (as a single model is).
std::vector<FleetEntry> checked_fleet(const SweepModel& m, double step_length) {
  auto fleet = fleet_entries(read_fleet_catalog(m.catalog, m.weights));
  for (const auto& e : fleet) {
    if (e.data_step_known) check_model_step({{"data", {{"dt", e.data_step_s}}}}, e.source, step_length);
  }
  return fleet;
}

}  // namespace

std::vector<double> run_sweep_job(const SweepConfig& c, const SweepJob& job, nlohmann::json* fleet) {
  std::unique_ptr<CarFollowingModel> model;
  StudyCommon common;
  const SweepModel* fleet_model = nullptr;  // a fleet of makes (any road but the platoon)
  if (fleet) *fleet = nullptr;
  if (job.model != kHumanModel) {
    const SweepModel* m = find_model(c, job.model);
    if (!m) throw InputError("job '" + job.key() + "': no model of that name in this sweep");
    if (m->is_fleet()) {
      if (job.scenario == "platoon") {
        throw InputError("job '" + job.key() + "': a fleet of makes (--fleet) drives a user's scenario (--sumocfg), the ring, the "
                         "bottleneck or the on-ramp; a platoon replays one car");
      }
      fleet_model = m;
    }
    if (!m->path.empty()) {
      LoadedModel loaded = load_model(m->path);
      check_model_step(loaded.meta, m->path, c.step_length);
      model = std::move(loaded.model);
      common.envelope = Envelope::from_meta(loaded.meta, m->path);
    }
  }
  common.session.backend = parse_backend(c.backend);
  common.session.seed = job.seed;
  common.session.step_length_s = c.step_length;
  common.netconvert = c.netconvert;
  common.type.car_follow_model = "ACC";  // the equipped vehicles' own type: SUMO's ACC
  std::string dir_name = job.key();
  std::replace(dir_name.begin(), dir_name.end(), ':', '_');
  const std::filesystem::path work = std::filesystem::absolute(c.out_dir) / "work" / dir_name;
  std::error_code ec;
  std::filesystem::remove_all(work, ec);  // a killed earlier attempt may have left files
  common.work_dir = work;
  common.record = true;
  common.mixed.enabled = true;
  common.mixed.share = job.penetration / 100.0;
  common.mixed.seed = static_cast<std::uint64_t>(job.seed);
  common.mixed.human_model = c.human_model;
  common.mixed.sigma = c.sigma;
  common.warn = [](const std::string& msg) { std::fprintf(stderr, "racer-sumo: warning: %s\n", msg.c_str()); };
  common.safety = c.safety;
  common.set_speed_from_road = c.set_speed_from_road;

  StudyResult r;
  RunMetricsOptions mo;
  if (job.scenario == "ring") {
    RingOptions o;
    o.common = common;
    o.vehicles = c.ring_vehicles;
    o.ring.circumference_m = c.ring_length_m;
    o.duration_s = c.ring_duration_s;
    o.perturb_at_s = c.ring_perturb_at_s;
    o.perturb_decel = c.ring_perturb_decel;
    o.perturb_s = c.ring_perturb_s;
    if (fleet_model && job.penetration > 0) o.fleet = checked_fleet(*fleet_model, c.step_length);
    r = run_ring(model.get(), o);
    if (fleet && fleet_model) *fleet = r.metrics.value("fleet", nlohmann::json());
    mo.from_s = o.perturb_at_s;
    mo.loop_x_m = 1.0;  // the ring's induction loop: 1 m into q0, where positions start
    mo.ring_length_m = r.metrics.value("ring_length_m", c.ring_length_m);
    mo.amplification = RunMetricsOptions::Amplification::kRingGrowth;
    mo.growth_from_s = o.perturb_at_s + o.perturb_s + 10.0;  // once the pulse has spread to its followers
  } else if (job.scenario == "bottleneck") {
    BottleneckOptions o;
    o.common = common;
    o.road.length_m = c.bottleneck_length_m;
    o.road.neck_start_m = c.bottleneck_neck_start_m;
    o.road.neck_end_m = c.bottleneck_neck_end_m;
    o.road.vehicles_per_hour = c.bottleneck_demand;
    o.road.duration_s = c.bottleneck_duration_s;
    o.warmup_s = c.bottleneck_warmup_s;
    o.perturb_decel = c.bottleneck_perturb_decel;
    o.perturb_s = c.bottleneck_perturb_s;
    if (fleet_model && job.penetration > 0) o.fleet = checked_fleet(*fleet_model, c.step_length);
    r = run_bottleneck(model.get(), o);
    if (fleet && fleet_model) *fleet = r.metrics.value("fleet", nlohmann::json());
    mo.from_s = o.warmup_s;
    // Traces start at 0 with the front one vehicle length into the road ("base" departures).
    mo.loop_x_m = o.road.neck_end_m + o.road.detector_pos_m - common.type.length_m;
    mo.amplification = RunMetricsOptions::Amplification::kPulseFollowers;
    // (null when no car was on the neck at the pulse's time: a short run; no amplification then)
    const nlohmann::json& pulsed = r.metrics["perturbation"]["vehicle"];
    mo.pulsed_vehicle = pulsed.is_string() ? pulsed.get<std::string>() : "";
    mo.section_x0 = o.road.neck_start_m - common.type.length_m;
    mo.section_x1 = o.road.neck_end_m - common.type.length_m;
  } else if (job.scenario == "onramp") {
    OnRampOptions o;
    o.common = common;
    o.road.lanes = c.onramp_lanes;
    o.road.main_vehicles_per_hour = c.onramp_demand;
    o.road.ramp_vehicles_per_hour = c.onramp_ramp_demand;
    o.road.duration_s = c.onramp_duration_s;
    o.warmup_s = c.onramp_warmup_s;
    if (fleet_model && job.penetration > 0) o.fleet = checked_fleet(*fleet_model, c.step_length);
    r = run_onramp(model.get(), o);
    if (fleet && fleet_model) *fleet = r.metrics["fleet"];
    mo.from_s = o.warmup_s;
  } else if (job.scenario != "platoon") {
    // The user's scenario: its own vehicles are the humans; a share of from_type's is switched.
    ScenarioRunOptions o;
    o.sumocfg = c.sumocfg;
    o.session = common.session;
    o.safety = common.safety;
    o.set_speed_from_road = common.set_speed_from_road;
    o.sumo_seed_set = true;
    o.seed = static_cast<std::uint64_t>(job.seed);
    o.step_length_s = c.step_length;
    o.end_s = c.scenario_end_s > 0.0 ? c.scenario_end_s : -1.0;
    o.warmup_s = c.scenario_warmup_s;
    o.work_dir = work / "run";
    o.warn = common.warn;
    o.note = [](const std::string&) {};
    if (fleet_model && job.penetration > 0) {
      // One target per make, each at the sweep's step (as a single model is).
      for (auto& e : checked_fleet(*fleet_model, c.step_length)) {
        e.data_step_s = c.step_length;
        e.data_step_known = true;
        o.fleet.push_back(std::move(e));
      }
      o.share = job.penetration / 100.0;
      o.from_type = c.from_type;
    } else if (job.model != kHumanModel && job.penetration > 0) {
      FleetEntry e;
      e.type = "racer_" + job.model;
      if (model) {
        e.model = std::shared_ptr<const CarFollowingModel>(std::move(model));
        e.source = find_model(c, job.model)->path;
        e.envelope = common.envelope;
      }
      e.data_step_s = c.step_length;
      e.data_step_known = true;
      o.fleet.push_back(e);
      o.share = job.penetration / 100.0;
      o.from_type = c.from_type;
    }
    ScenarioRunResult sr = run_scenario(o);
    if (fleet) *fleet = sr.metrics["fleet"];
    r.metrics = std::move(sr.metrics);
    r.steps = sr.steps;
    r.wall_s = sr.wall_s;
    mo.from_s = c.scenario_warmup_s;
  } else {
    PlatoonOptions o;
    o.common = common;
    o.followers = c.platoon_followers;
    DisturbanceSpec d;
    d.kind = Disturbance::kDip;
    d.start_s = 20.0;
    d.duration_s = c.platoon_duration_s;
    o.profile = builtin_profile(d, c.step_length);
    o.warmup_s = 5.0;
    r = run_platoon(model.get(), o);
    mo.from_s = d.start_s;
    // Half-way along the leader's drive, where the road's induction loop is.
    mo.loop_x_m = r.traces.empty() || r.traces[0].x.empty() ? 0.0 : 0.5 * (r.traces[0].x.front() + r.traces[0].x.back());
  }
  if (c.trajectories && !r.traces.empty() && !c.seeds.empty() && job.seed == c.seeds.front() && !c.penetrations.empty() &&
      (job.penetration == *std::min_element(c.penetrations.begin(), c.penetrations.end()) ||
       job.penetration == *std::max_element(c.penetrations.begin(), c.penetrations.end()))) {
    write_file_atomically(std::filesystem::path(c.out_dir) / "trajectories" / (dir_name + ".csv"), traces_csv(r.traces),
                          Overwrite::kYes);
  }
  std::filesystem::remove_all(work, ec);
  return run_metrics(r, mo);
}

}  // namespace racer::sumo
