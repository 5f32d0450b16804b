// racer-sumo ring: Sugiyama's single-lane ring with every vehicle driven by the model.
#include "cli/common.h"

namespace racer::sumo::cli {
namespace {

struct RingCliOptions {
  CommonOptions common;
  RingOptions ring;
};

int run_ring_cmd(const RingCliOptions& o) {
  Prepared p = prepare(o.common);
  RingOptions ro = o.ring;
  ro.common = p.common;
  const StudyResult r = run_ring(p.model.get(), ro);
  write_outputs(o.common, r);
  return 0;
}

const Subcommand kRing{"ring", "Sugiyama-style ring road (400 m, 22 vehicles): stop-and-go waves?", [](CLI::App& app) {
  auto o = std::make_shared<RingCliOptions>();
  add_common_options(app, o->common);
  app.add_option("--vehicles", o->ring.vehicles, "Vehicles on the ring (all driven by --model)")
      ->check(CLI::Range(2, 10000))
      ->capture_default_str();
  app.add_option("--length", o->ring.ring.circumference_m, "Ring circumference, m")->check(CLI::Range(40.0, 1e6))->capture_default_str();
  app.add_option("--duration", o->ring.duration_s, "Run length, s")->check(CLI::Range(0.1, 1e6))->capture_default_str();
  app.add_option("--initial-speed", o->ring.initial_speed, "Everyone's speed at t = 0, m/s")->capture_default_str();
  app.add_option("--perturb-at", o->ring.perturb_at_s, "When vehicle v00 brakes briefly, s")->capture_default_str();
  app.add_option("--perturb-for", o->ring.perturb_s, "How long it brakes, s")->capture_default_str();
  app.add_option("--perturb-decel", o->ring.perturb_decel, "How hard, m/s^2")->capture_default_str();
  return std::function<int()>([o] { return run_ring_cmd(*o); });
}, 20};

}  // namespace
}  // namespace racer::sumo::cli
