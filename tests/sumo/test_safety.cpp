// The driver layer (--safety sumo, control/safety.h) in real SUMO: a model that drives into its
// leader collides without it and never with it (every step SUMO changed the command counted as an
// intervention); a model outside its training envelope (one not defined everywhere) is handed to
// SUMO's model of the vType and taken back, once per excursion, by the policy's hysteresis.
#include <algorithm>
#include <cmath>
#include <memory>

#include <gtest/gtest.h>

#include "models/ovrv.h"
#include "study/study.h"
#include "sumo_test_util.h"

namespace racer::sumo {
namespace {

using test::ScratchDir;

// Accelerates at 1.5 m/s^2 whatever the gap: a controller that will drive into a braking leader.
class Reckless final : public CarFollowingModel {
 public:
  std::string kind() const override { return "test-reckless"; }
  double acceleration(std::span<const CfState>) const override { return 1.5; }
  nlohmann::json params_json() const override { return {}; }
  std::unique_ptr<CarFollowingModel> clone() const override { return std::make_unique<Reckless>(*this); }
};

PlatoonOptions dip_platoon(const std::filesystem::path& dir, int followers, SafetyMode safety) {
  PlatoonOptions o;
  o.common = test::common_options(dir);
  o.common.safety.mode = safety;
  o.followers = followers;
  DisturbanceSpec d;
  d.kind = Disturbance::kDip;
  d.base_speed = 14.0;
  d.amplitude = 10.0;
  d.rate = 2.0;
  d.start_s = 10.0;
  d.duration_s = 60.0;
  o.profile = builtin_profile(d, 0.1);
  o.warmup_s = 2.0;
  return o;
}

TEST(SumoSafety, RecklessModelCollidesWithoutTheLayerAndNeverWithIt) {
  ScratchDir dir;
  const Reckless model;
  const StudyResult off = run_platoon(&model, dip_platoon(dir.path() / "off", 4, SafetyMode::kOff));
  EXPECT_GT(off.metrics["collisions"].get<int>(), 0);
  EXPECT_EQ(off.metrics["safety"], "off");
  EXPECT_EQ(off.metrics["interventions"], 0);
  const StudyResult on = run_platoon(&model, dip_platoon(dir.path() / "on", 4, SafetyMode::kSumo));
  EXPECT_EQ(on.metrics["collisions"], 0);
  EXPECT_EQ(on.metrics["safety"], "sumo");
  EXPECT_GT(on.metrics["min_gap_m"].get<double>(), 0.0);
  // It ran into its leader's safe speed again and again, and each such step is counted.
  const auto interventions = on.metrics["interventions"].get<std::size_t>();
  const auto steps = on.metrics["responsible_vehicle_steps"].get<std::size_t>();
  EXPECT_GT(interventions, steps / 4);
  EXPECT_NEAR(on.metrics["safety_interventions"].get<double>(), 1000.0 * interventions / steps, 1e-9);
  EXPECT_NEAR(on.metrics["own_command_share"].get<double>(), 1.0 - static_cast<double>(interventions) / steps, 1e-9);
  EXPECT_EQ(on.metrics["handover_share"], 0.0);  // the default envelope is wide: nothing to hand over
  // Each of those steps is one class: the bounded ones are the interventions, the rest its own law's.
  const auto& d = on.metrics["drivers"];
  EXPECT_EQ(d["safe_speed_bounded"].get<std::size_t>(), interventions);
  EXPECT_EQ(d["own_physics"].get<std::size_t>() + d["free_road"].get<std::size_t>() + interventions, steps);
  // Between interventions the model's command is applied exactly: its acceleration where SUMO let it.
  std::size_t exact = 0;
  for (std::size_t k = 21; k < on.traces[1].a.size(); ++k) exact += std::abs(on.traces[1].a[k] - 1.5) < 1e-6;
  EXPECT_GT(exact, 20u);
}

TEST(SumoSafety, OutsideTheEnvelopeSumoDrivesAndTheModelTakesBackOnce) {
  ScratchDir dir;
  // A model that is not defined everywhere (a law that is is never handed over: test_accounting.cpp).
  auto model = std::make_unique<test::BareOvrv>();
  PlatoonOptions o = dip_platoon(dir.path(), 3, SafetyMode::kSumo);
  o.common.envelope.v_min = 8.0;  // the dip goes down to 4 m/s
  o.common.envelope.from_model = true;
  const StudyResult r = run_platoon(model.get(), o);
  EXPECT_EQ(r.metrics["collisions"], 0);
  const double share = r.metrics["handover_share"].get<double>();
  EXPECT_DOUBLE_EQ(r.metrics["drivers"]["handed_to_sumo_share"].get<double>(), share);
  EXPECT_GT(share, 0.05);
  EXPECT_LT(share, 0.8);
  // One hand-over per follower and excursion below v_min: the hysteresis does not flip.
  EXPECT_EQ(r.metrics["handovers"], 3);
  for (std::size_t i = 1; i <= 3; ++i) {
    const auto& tr = r.traces[i];
    const auto handed = std::count(tr.mode.begin(), tr.mode.end(), 4);
    EXPECT_GT(handed, 10) << tr.id;
    EXPECT_EQ(tr.mode.back(), 1) << tr.id << " is driven by the model again at the end";
    // Handed over only below v_min, taken back only above v_min + 0.5 m/s.
    for (std::size_t k = 1; k < tr.mode.size(); ++k) {
      if (tr.mode[k] == 4 && tr.mode[k - 1] == 1) {
        EXPECT_LT(tr.v[k], 8.0) << tr.id << " at row " << k;
      }
      if (tr.mode[k] == 1 && tr.mode[k - 1] == 4) {
        EXPECT_GE(tr.v[k], 8.5) << tr.id << " at row " << k;
      }
    }
  }
  // The envelope check said before the run that the platoon's slowest state is outside.
  EXPECT_FALSE(r.metrics["envelope_check"]["inside"].get<bool>());
}

}  // namespace
}  // namespace racer::sumo
