// The platoon study (racer-sumo platoon, the demo's) starts each follower a model drives at the
// model's equilibrium gap at the leader's initial speed, found by bisection over the envelope's
// spacings: behind a steady leader the platoon then stays steady from the first step. Checked with
// OVRV, whose equilibrium is s = eta + tau v in closed form.
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "models/ovrv.h"
#include "study/study.h"
#include "sumo_test_util.h"

namespace racer::sumo {
namespace {

PlatoonOptions steady_platoon(const std::filesystem::path& dir, double speed) {
  PlatoonOptions o;
  o.common = test::common_options(dir);
  o.followers = 4;
  DisturbanceSpec d;
  d.kind = Disturbance::kDip;
  d.base_speed = speed;
  d.start_s = 1000.0;  // after the end: a steady leader
  d.duration_s = 30.0;
  o.profile = builtin_profile(d, 0.1);
  o.warmup_s = 5.0;
  return o;
}

TEST(SumoPlatoonStart, FollowersStartAtTheModelsEquilibriumGapAndStaySteady) {
  test::ScratchDir dir;
  const OvrvParams p{0.1, 0.3, 5.0, 1.5};
  const OvrvModel law(p);
  const double v = 20.0, s_eq = p.eta + p.tau * v;  // OVRV's equilibrium: 35 m, not 2 + 1.5 v = 32 m
  const StudyResult r = run_platoon(&law, steady_platoon(dir.path() / "eq", v));
  const auto& start = r.metrics["start"];
  EXPECT_DOUBLE_EQ(start["leader_speed_mps"].get<double>(), v);
  ASSERT_EQ(start["gaps_m"].size(), 4u);
  for (std::size_t i = 0; i < 4; ++i) {
    EXPECT_NEAR(start["gaps_m"][i].get<double>(), s_eq, 1e-6) << i;
    EXPECT_EQ(start["gap_rules"][i], "equilibrium");
    const auto& tr = r.traces[i + 1];
    EXPECT_NEAR(tr.s.front(), s_eq, 1e-3) << tr.id;
    // Steady from the first row to the last (at the old 32 m start this law slowed to open the gap).
    for (std::size_t k = 0; k < tr.v.size(); ++k) ASSERT_NEAR(tr.v[k], v, 1e-3) << tr.id << " row " << k;
  }
  // SUMO's own drivers (no model) start by the default rule.
  const StudyResult sumo = run_platoon(nullptr, steady_platoon(dir.path() / "sumo", v));
  EXPECT_EQ(sumo.metrics["start"]["gap_rules"][0], "default");
  EXPECT_NEAR(sumo.metrics["start"]["gaps_m"][0].get<double>(), 2.0 + 1.5 * v, 1e-9);
}

TEST(SumoPlatoonStart, WithoutAnEquilibriumInTheEnvelopeTheDefaultGapAndAWarning) {
  test::ScratchDir dir;
  const OvrvModel law({0.1, 0.3, 5.0, 1.5});
  PlatoonOptions o = steady_platoon(dir.path(), 20.0);
  o.followers = 2;
  o.common.envelope.s_max = 20.0;  // the equilibrium (35 m) lies beyond
  std::vector<std::string> warnings;
  o.common.warn = [&](const std::string& w) { warnings.push_back(w); };
  const StudyResult r = run_platoon(&law, o);
  EXPECT_EQ(r.metrics["start"]["gap_rules"][0], "default");
  EXPECT_NEAR(r.metrics["start"]["gaps_m"][1].get<double>(), 32.0, 1e-9);
  std::size_t said = 0;
  for (const auto& w : warnings) said += w.find("no equilibrium gap") != std::string::npos;
  EXPECT_EQ(said, 2u);
}

}  // namespace
}  // namespace racer::sumo
