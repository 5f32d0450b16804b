// racer-sumo bottleneck: a flow of vehicles through a road section with a lower speed limit.
#include "cli/common.h"

namespace racer::sumo::cli {
namespace {

struct BottleneckCliOptions {
  CommonOptions common;
  BottleneckOptions b;
};

int run_bottleneck_cmd(const BottleneckCliOptions& o) {
  Prepared p = prepare(o.common);
  BottleneckOptions bo = o.b;
  bo.common = p.common;
  const StudyResult r = run_bottleneck(p.model.get(), bo);
  write_outputs(o.common, r);
  return 0;
}

const Subcommand kBottleneck{"bottleneck", "A road with a slower section: throughput at a detector after it", [](CLI::App& app) {
  auto o = std::make_shared<BottleneckCliOptions>();
  add_common_options(app, o->common);
  app.add_option("--demand", o->b.road.vehicles_per_hour, "Vehicles per hour entering the road")->capture_default_str();
  app.add_option("--controlled-share", o->b.controlled_share, "Fraction of vehicles driven by --model (the rest: --sumo-model)")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  app.add_option("--length", o->b.road.length_m, "Road length, m")->capture_default_str();
  app.add_option("--neck-start", o->b.road.neck_start_m, "Where the slow section starts, m")->capture_default_str();
  app.add_option("--neck-end", o->b.road.neck_end_m, "Where it ends, m")->capture_default_str();
  app.add_option("--speed-limit", o->b.road.speed_limit, "Speed limit outside the slow section, m/s")->capture_default_str();
  app.add_option("--neck-speed-limit", o->b.road.neck_speed_limit, "Speed limit in the slow section, m/s")->capture_default_str();
  app.add_option("--duration", o->b.road.duration_s, "Run length (and insertion period), s")->capture_default_str();
  app.add_option("--warmup", o->b.warmup_s, "The detector counts from here, s")->capture_default_str();
  return std::function<int()>([o] { return run_bottleneck_cmd(*o); });
}, 30};

}  // namespace
}  // namespace racer::sumo::cli
