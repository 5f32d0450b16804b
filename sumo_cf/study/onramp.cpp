#include <memory>

#include "common/error.h"
#include "study/mixed.h"
#include "study/scenario_run.h"
#include "study/study.h"

namespace racer::sumo {

StudyResult run_onramp(const CarFollowingModel* model, const OnRampOptions& o) {
  const MixedTraffic& mix = o.common.mixed;
  if (!(o.controlled_share >= 0.0 && o.controlled_share <= 1.0)) throw InputError("the controlled share must be within [0, 1]");
  const VehicleTypeSpec type = mix.enabled ? human_vtype(o.common.type, mix) : o.common.type;
  OnRampSpec road = o.road;
  road.step_length_s = o.common.session.step_length_s;
  const Scenario sc = build_onramp(o.common.work_dir / "scenario", road, type, o.common.netconvert);

  ScenarioRunOptions ro;
  ro.sumocfg = sc.config_file;
  ro.session = o.common.session;
  ro.safety = o.common.safety;
  ro.sumo_seed_set = true;
  ro.seed = mix.enabled ? mix.seed : 0;
  ro.step_length_s = o.common.session.step_length_s;
  ro.warmup_s = o.warmup_s;
  ro.work_dir = o.common.work_dir / "run";
  ro.record_trajectories = o.common.record;
  ro.warn = o.common.warn;
  ro.note = [](const std::string&) {};  // the study chose the step itself
  const double share = mix.enabled ? mix.share : (model ? o.controlled_share : 0.0);
  const bool makes = !o.fleet.empty();
  if (makes && (model || !mix.enabled)) throw InputError("the on-ramp's fleet of makes is a mixed-traffic run without a model");
  if (makes && share > 0.0) {
    // One penetration target per make, at the study's step (as a single model is).
    for (FleetEntry e : o.fleet) {
      e.data_step_s = ro.step_length_s;
      e.data_step_known = true;
      ro.fleet.push_back(std::move(e));
    }
    ro.share = share;
    ro.from_type = type.id;
  } else if (share > 0.0 && (model || mix.enabled)) {
    FleetEntry e;
    e.type = model ? "racer" : "sumo-acc";
    e.source = model ? model->kind() : "";
    // The caller owns the model for the whole run; the fleet only borrows it.
    if (model) e.model = std::shared_ptr<const CarFollowingModel>(model, [](const CarFollowingModel*) {});
    e.envelope = o.common.envelope;
    e.data_step_s = ro.step_length_s;
    e.data_step_known = true;
    ro.fleet.push_back(e);
    ro.share = share;
    ro.from_type = type.id;
  }
  ScenarioRunResult r = run_scenario(ro);
  StudyResult res;
  res.metrics = std::move(r.metrics);
  auto& m = res.metrics;
  m["scenario"] = "onramp";
  m["model"] = model ? model->kind() : makes && share > 0.0 ? "fleet" : mix.enabled && share > 0.0 ? "sumo:ACC" : "sumo:" + type.car_follow_model;
  m["road"] = {{"lanes", road.lanes},          {"upstream_m", road.upstream_m},   {"merge_m", road.merge_m},
               {"downstream_m", road.downstream_m}, {"ramp_m", road.ramp_m}, {"speed_limit_mps", road.speed_limit},
               {"ramp_speed_limit_mps", road.ramp_speed_limit}, {"main_demand_veh_per_h", road.main_vehicles_per_hour},
               {"ramp_demand_veh_per_h", road.ramp_vehicles_per_hour}, {"duration_s", road.duration_s}};
  if (mix.enabled) {
    m["equipped_share"] = mix.share;
    m["human_model"] = mix.human_model;
    m["human_sigma"] = mix.sigma;
  }
  m["controlled_share"] = model ? share : 0.0;
  m["envelope"] = o.common.envelope.to_json();
  res.vehicles_csv = std::move(r.vehicles_csv);
  res.traces = std::move(r.traces);
  res.steps = r.steps;
  res.wall_s = r.wall_s;
  return res;
}

}  // namespace racer::sumo
