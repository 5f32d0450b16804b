// The sweep's measured string stability against the analytic one: for an OVRV parameter set on
// each side of the boundary k2 tau + k1 tau^2 / 2 = 1 (lambda2 of measure/string_stability.h), the
// ring's and the bottleneck's amplification (measure/run_metrics.h), measured in SUMO with every
// vehicle driven by the model, must be > 1 exactly when lambda2 > 0.
#include <algorithm>
#include <cmath>
#include <cstdio>

#include <gtest/gtest.h>

#include "measure/run_metrics.h"
#include "measure/string_stability.h"
#include "models/ovrv.h"
#include "runtime/model_file.h"
#include "study/sweep.h"
#include "sumo_test_util.h"

namespace racer::sumo {
namespace {

using test::ScratchDir;

double metric(const std::vector<double>& values, const std::string& name) {
  const auto& names = run_metric_names();
  return values.at(static_cast<std::size_t>(std::find(names.begin(), names.end(), name) - names.begin()));
}

TEST(SweepStringStability, RingAndBottleneckAmplificationAgreeInSignWithLambda2) {
  ScratchDir dir;
  struct Set {
    const char* name;
    OvrvParams p;
  };
  const Set sets[] = {{"stable", {0.1, 1.0, 5.0, 1.2}},     // k2 tau + k1 tau^2 / 2 = 1.27
                      {"unstable", {0.08, 0.4, 5.0, 1.2}}};  // 0.54
  SweepConfig c;
  c.out_dir = dir.path() / "sweep";

  c.ring_duration_s = 200.0;
  c.bottleneck_duration_s = 300.0;
  c.trajectories = false;
  for (const auto& set : sets) {
    const auto file = dir.path() / (std::string(set.name) + ".json");
    save_model(file, OvrvModel(set.p), nlohmann::json::object(), Overwrite::kYes);
    c.models.push_back({set.name, file.string()});
  }
  for (const auto& set : sets) {
    const OvrvModel model(set.p);
    const double lambda2 = string_stability_at(model, 10.0).lambda2;
    for (const char* scenario : {"ring", "bottleneck"}) {
      const auto values = run_sweep_job(c, {scenario, set.name, 100, 0});
      const double a = metric(values, "amplification");
      ASSERT_TRUE(std::isfinite(a)) << scenario << " " << set.name;
      EXPECT_EQ(a > 1.0, lambda2 > 0.0) << scenario << " " << set.name << ": amplification " << a << ", lambda2 " << lambda2;
      EXPECT_EQ(metric(values, "collisions"), 0.0) << scenario << " " << set.name;
      std::printf("%s %s: amplification %.4f (lambda2 %.3f), interventions %.2f per 1000\n", scenario, set.name, a, lambda2,
                  metric(values, "safety_interventions"));
    }
  }
}

}  // namespace
}  // namespace racer::sumo
