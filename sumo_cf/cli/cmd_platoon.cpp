// racer-sumo platoon: N model-driven followers behind a scripted leader on a straight road.
#include <filesystem>

#include "cli/common.h"
#include "study/leader_profile.h"

namespace racer::sumo::cli {
namespace {

struct PlatoonCliOptions {
  CommonOptions common;
  int vehicles = 10;
  std::string leader = "sinusoid";
  DisturbanceSpec disturbance;
  double warmup = 5.0;
  double initial_gap = 0.0;
};

int run_platoon_cmd(const PlatoonCliOptions& o) {
  Prepared p = prepare(o.common);
  PlatoonOptions po;
  po.common = p.common;
  po.followers = o.vehicles;
  po.warmup_s = o.warmup;
  po.initial_gap_m = o.initial_gap;
  const double dt = o.common.step_length;
  if (o.leader == "sinusoid" || o.leader == "step" || o.leader == "dip") {
    DisturbanceSpec d = o.disturbance;
    d.kind = parse_disturbance(o.leader);
    po.profile = builtin_profile(d, dt);
  } else {
    po.profile = profile_from_file(o.leader, dt);
  }
  const StudyResult r = run_platoon(p.model.get(), po);
  write_outputs(o.common, r);
  return 0;
}

const Subcommand kPlatoon{"platoon", "N followers behind a scripted leader on a straight road", [](CLI::App& app) {
  auto o = std::make_shared<PlatoonCliOptions>();
  o->common.safety = "off";  // model evaluation: the model's command exactly
  add_common_options(app, o->common);
  app.add_option("--vehicles", o->vehicles, "Number of followers behind the leader (all driven by --model)")
      ->check(CLI::Range(1, 100000))
      ->capture_default_str();
  app.add_option("--leader", o->leader,
                 "The leader's speed: sinusoid, step or dip (built in), or a trajectory CSV (pair, platoon3 or "
                 "OpenACC) whose lead vehicle is replayed; its followers become the reference (replay_rmse)")
      ->capture_default_str();
  app.add_option("--base-speed", o->disturbance.base_speed, "Built-in leader: cruising speed, m/s")->capture_default_str();
  app.add_option("--amplitude", o->disturbance.amplitude,
                 "Built-in leader: sinusoid amplitude / step size / dip depth, m/s")->capture_default_str();
  app.add_option("--period", o->disturbance.period_s, "Sinusoid period, s")->capture_default_str();
  app.add_option("--rate", o->disturbance.rate, "Dip braking and recovery rate, m/s^2")->capture_default_str();
  app.add_option("--start", o->disturbance.start_s, "Built-in leader: when the disturbance starts, s")->capture_default_str();
  app.add_option("--duration", o->disturbance.duration_s, "Built-in leader: run length, s")->capture_default_str();
  app.add_option("--warmup", o->warmup,
                 "Seconds the followers are scripted (real speeds when replaying) before the model drives")
      ->check(CLI::Range(0.0, 1e6))
      ->capture_default_str();
  app.add_option("--initial-gap", o->initial_gap,
                 "Initial bumper-to-bumper gap of every follower, m (0: the file's gaps, else 2 m + 1.5 s x speed)")
      ->capture_default_str();
  return std::function<int()>([o] { return run_platoon_cmd(*o); });
}, 10};

}  // namespace
}  // namespace racer::sumo::cli
