// racer-sumo onramp: a multi-lane motorway with an on-ramp merge; the model drives a share of the cars.
#include "cli/common.h"

namespace racer::sumo::cli {
namespace {

struct OnRampCliOptions {
  CommonOptions common;
  OnRampOptions o;
};

int run_onramp_cmd(const OnRampCliOptions& c) {
  Prepared p = prepare(c.common);
  OnRampOptions o = c.o;
  o.common = p.common;
  const StudyResult r = run_onramp(p.model.get(), o);
  write_outputs(c.common, r);
  return 0;
}

const Subcommand kOnRamp{"onramp", "A multi-lane motorway with an on-ramp merge: lane changes, merging, fuel", [](CLI::App& app) {
  auto c = std::make_shared<OnRampCliOptions>();
  add_common_options(app, c->common);
  auto& r = c->o.road;
  app.add_option("--controlled-share", c->o.controlled_share,
                 "Fraction of the departing cars driven by --model (drawn per vehicle from --seed); the rest: --sumo-model")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  app.add_option("--lanes", r.lanes, "Motorway lanes (the ramp adds an acceleration lane)")->check(CLI::Range(1, 6))->capture_default_str();
  app.add_option("--upstream", r.upstream_m, "Motorway before the merge, m")->capture_default_str();
  app.add_option("--merge", r.merge_m, "Acceleration lane, m")->capture_default_str();
  app.add_option("--downstream", r.downstream_m, "Motorway after the merge, m")->capture_default_str();
  app.add_option("--speed-limit", r.speed_limit, "Motorway speed limit, m/s")->capture_default_str();
  app.add_option("--ramp-speed-limit", r.ramp_speed_limit, "Ramp speed limit, m/s")->capture_default_str();
  app.add_option("--demand", r.main_vehicles_per_hour, "Motorway demand, veh/h over all lanes")->capture_default_str();
  app.add_option("--ramp-demand", r.ramp_vehicles_per_hour, "Ramp demand, veh/h")->capture_default_str();
  app.add_option("--duration", r.duration_s, "Run length (and insertion period), s")->capture_default_str();
  app.add_option("--warmup", c->o.warmup_s, "Traffic statistics count from here, s")->capture_default_str();
  return std::function<int()>([c] { return run_onramp_cmd(*c); });
}, 35};

}  // namespace
}  // namespace racer::sumo::cli
