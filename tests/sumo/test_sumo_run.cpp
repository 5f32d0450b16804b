// Integration tests against Debian's SUMO 1.15: platoon, ring, bottleneck, the NaN fallback,
// libtraci against libsumo, and the failure paths (missing binaries, broken scenarios).
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <algorithm>
#include <fstream>
#include <ostream>
#include <sys/wait.h>

#include <gtest/gtest.h>

#include "common/error.h"
#include "sim/process.h"
#include "sim/scenario.h"
#include "sim/session.h"
#include "study/study.h"
#include "sumo_test_util.h"

namespace racer::sumo {

// "libsumo", not the enum's bytes, in gtest's parameter printout and ctest's test names (found by
// argument-dependent lookup, so it lives in the enum's namespace).
void PrintTo(BackendKind kind, std::ostream* os) { *os << to_string(kind); }

namespace {

using test::ScratchDir;

using test::short_platoon;

TEST(SumoPlatoon, TenOvrvFollowersNoCollisionAndFullMetrics) {
  ScratchDir dir;
  auto model = test::ovrv_through_file(dir.path());
  const PlatoonOptions o = short_platoon(dir.path(), 10, Disturbance::kDip);
  const StudyResult r = run_platoon(model.get(), o);
  EXPECT_EQ(r.steps, 600u);
  ASSERT_EQ(r.traces.size(), 11u);
  const auto& m = r.metrics;
  EXPECT_EQ(m["collisions"], 0);
  EXPECT_EQ(m["fallbacks"], 0);
  // One batched call per step from the last warm-up row on (rows 19 .. 600).
  EXPECT_EQ(m["inference_calls"], 600 - 20 + 1 + 1);
  EXPECT_GT(m["min_gap_m"].get<double>(), 10.0);
  EXPECT_GT(m["min_ttc_s"].get<double>(), 1.0);
  ASSERT_EQ(m["amplification"]["links"].size(), 10u);
  // Stable OVRV damps the dip down the platoon.
  EXPECT_LT(m["amplification"]["last_over_first_speed_std_ratio"].get<double>(), 1.0);
  EXPECT_EQ(m["detector"]["vehicles"], 11);
  // getLeader's gap plus minGap is the bumper gap we placed: the model's equilibrium at the leader's
  // 20 m/s, for OVRV eta + tau v (bisection to 1e-9 m).
  const OvrvParams p = test::stable_ovrv();
  EXPECT_NEAR(r.traces[1].s[0], p.eta + p.tau * 20.0, 1e-8);
  EXPECT_EQ(m["start"]["gap_rules"][9], "equilibrium");
  // The leader follows its script exactly (setSpeed with speed mode 0 holds from the next step).
  for (std::size_t k = 0; k < r.traces[0].v.size(); ++k) ASSERT_DOUBLE_EQ(r.traces[0].v[k], o.profile.speed[k]);
  // Positions follow SUMO's Euler update with the new speed.
  EXPECT_NEAR(r.traces[0].x[1] - r.traces[0].x[0], 0.1 * o.profile.speed[1], 1e-9);
}

TEST(SumoPlatoon, SumoAloneBaselineRuns) {
  ScratchDir dir;
  const StudyResult r = run_platoon(nullptr, short_platoon(dir.path(), 5, Disturbance::kStep));
  EXPECT_EQ(r.metrics["model"], "sumo:ACC");
  EXPECT_EQ(r.metrics["collisions"], 0);
  EXPECT_EQ(r.metrics["inference_calls"], 0);
  EXPECT_GT(r.metrics["min_gap_m"].get<double>(), 2.0);
}

TEST(SumoPlatoon, NanOutputFallsBackToSumoAndRunContinues) {
  ScratchDir dir;
  std::vector<std::string> warnings;
  PlatoonOptions o = short_platoon(dir.path(), 4, Disturbance::kDip);
  o.common.warn = [&](const std::string& w) { warnings.push_back(w); };
  const test::NanBelowSpeed model(test::stable_ovrv(), 18.0);  // the dip takes speeds below 18 m/s
  const StudyResult r = run_platoon(&model, o);
  EXPECT_EQ(r.steps, 600u);  // ran to the end
  EXPECT_EQ(r.metrics["fallbacks"], 4);
  // One warning per released vehicle (besides the envelope check's: the model has no equilibrium
  // below 18 m/s, where the dip goes).
  const auto nonfinite = std::count_if(warnings.begin(), warnings.end(),
                                       [](const std::string& w) { return w.find("non-finite") != std::string::npos; });
  EXPECT_EQ(nonfinite, 4);
  EXPECT_EQ(warnings.size(), 5u);
  EXPECT_EQ(r.metrics["collisions"], 0);
  for (std::size_t i = 1; i < r.traces.size(); ++i) {
    const auto& tr = r.traces[i];
    EXPECT_EQ(tr.mode.back(), 2) << tr.id;  // released
    for (double v : tr.v) ASSERT_TRUE(std::isfinite(v));
    // SUMO's model keeps driving it: it is not stuck at its last commanded speed.
    EXPECT_GT(tr.v.back(), 15.0) << tr.id;
  }
}

TEST(SumoPlatoon, AFollowerThatDrivesOffTheRoadIsDroppedAndTheRunGoesOn) {
  // Regression: a model that accelerates regardless of its gap (OVRV with a standstill gap of
  // -1000 m) drives through its leader and off the end of the road before the leader's profile is
  // over. SUMO then forgets the vehicle; the run used to abort with "Vehicle is not known".
  ScratchDir dir;
  std::vector<std::string> warnings;
  PlatoonOptions o = short_platoon(dir.path(), 3, Disturbance::kStep);
  o.common.warn = [&](const std::string& w) { warnings.push_back(w); };
  auto reckless = test::ovrv_through_file(dir.path(), OvrvParams{0.5, 0.0, -1000.0, 0.0});
  const StudyResult r = run_platoon(reckless.get(), o);
  EXPECT_EQ(r.steps, 600u);  // to the end of the leader's profile
  EXPECT_EQ(r.metrics["vehicles_left_road"], 3);
  EXPECT_GE(r.metrics["collisions"].get<int>(), 1);  // it drove through the leader on the way
  const auto left = std::count_if(warnings.begin(), warnings.end(),
                                  [](const std::string& w) { return w.find("left the road") != std::string::npos; });
  EXPECT_EQ(left, 3);
  // The leader is still on the road and recorded to the end.
  EXPECT_EQ(r.traces[0].v.size(), r.steps + 1);  // rows 0 .. steps
}

TEST(SumoRing, TwentyTwoOvrvVehiclesNoCollision) {
  ScratchDir dir;
  auto model = test::ovrv_through_file(dir.path());
  RingOptions o;
  o.common = test::common_options(dir.path());
  o.duration_s = 60.0;
  o.perturb_at_s = 10.0;
  const StudyResult r = run_ring(model.get(), o);
  const auto& m = r.metrics;
  EXPECT_NEAR(m["ring_length_m"].get<double>(), 400.0, 1.0);
  EXPECT_EQ(m["collisions"], 0);
  EXPECT_EQ(m["fallbacks"], 0);
  ASSERT_EQ(r.traces.size(), 22u);
  // Every vehicle sees its leader, also across the ends of the four edges: 400/22 - 5 m at t = 0.
  const double expected_gap = m["ring_length_m"].get<double>() / 22.0 - 5.0;
  for (const auto& tr : r.traces) {
    ASSERT_TRUE(std::isfinite(tr.s[0])) << tr.id;
    EXPECT_NEAR(tr.s[0], expected_gap, 0.5) << tr.id;
    for (double s : tr.s) ASSERT_TRUE(std::isfinite(s)) << tr.id;
  }
  EXPECT_GT(m["min_gap_m"].get<double>(), 2.0);
  EXPECT_GT(m["detector"]["vehicles"].get<int>(), 0);
}

nlohmann::json bottleneck_detector(const std::filesystem::path& dir, double demand) {
  BottleneckOptions o;
  o.common = test::common_options(dir);
  o.road.duration_s = 240.0;
  o.road.vehicles_per_hour = demand;
  o.warmup_s = 120.0;
  const StudyResult r = run_bottleneck(nullptr, o);
  EXPECT_EQ(r.metrics["collisions"], 0);
  return r.metrics["detector"];
}

TEST(SumoBottleneck, LowDemandPassesHighDemandIsCappedByTheNeck) {
  ScratchDir dir;
  const auto low = bottleneck_detector(dir.path() / "low", 600.0);
  // Below capacity everything that enters leaves: 120 s x 600 veh/h = 20 vehicles.
  EXPECT_NEAR(low["flow_veh_per_h"].get<double>(), 600.0, 60.0);
  const auto high = bottleneck_detector(dir.path() / "high", 3000.0);
  // Above capacity the 12 m/s section limits the discharge, well below the demand.
  EXPECT_LT(high["flow_veh_per_h"].get<double>(), 0.8 * 3000.0);
  EXPECT_GT(high["flow_veh_per_h"].get<double>(), low["flow_veh_per_h"].get<double>());
  EXPECT_GT(high["mean_speed_mps"].get<double>(), 5.0);
}

TEST(SumoLibtraci, SameTrajectoriesAsLibsumoAndNoProcessLeft) {
  ScratchDir dir;
  auto model = test::ovrv_through_file(dir.path());
  const StudyResult a = run_platoon(model.get(), short_platoon(dir.path() / "a", 3, Disturbance::kSinusoid));
  const StudyResult b =
      run_platoon(model.get(), short_platoon(dir.path() / "b", 3, Disturbance::kSinusoid, BackendKind::kLibtraci));
  EXPECT_EQ(b.metrics["backend"], "libtraci");
  ASSERT_EQ(a.traces.size(), b.traces.size());
  for (std::size_t i = 0; i < a.traces.size(); ++i) {
    ASSERT_EQ(a.traces[i].x.size(), b.traces[i].x.size());
    for (std::size_t k = 0; k < a.traces[i].x.size(); ++k) ASSERT_NEAR(a.traces[i].x[k], b.traces[i].x[k], 1e-9);
  }
  EXPECT_EQ(test::child_processes(), 0);
}

TEST(SumoErrors, MissingSumoBinaryIsAClearErrorAtOnce) {
  ScratchDir dir;
  auto model = test::ovrv_through_file(dir.path());
  PlatoonOptions o = short_platoon(dir.path(), 2, Disturbance::kStep, BackendKind::kLibtraci);
  o.common.session.sumo_binary = "no-such-sumo-binary";
  const auto t0 = std::chrono::steady_clock::now();
  try {
    run_platoon(model.get(), o);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("no-such-sumo-binary' was not found"), std::string::npos) << e.what();
  }
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 5.0);
  EXPECT_EQ(test::child_processes(), 0);
}

TEST(SumoErrors, MissingNetconvertIsAClearError) {
  ScratchDir dir;
  try {
    build_straight(dir.path(), StraightSpec{}, VehicleTypeSpec{}, {}, "no-such-netconvert");
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("netconvert"), std::string::npos);
  }
}

class BrokenScenario : public ::testing::TestWithParam<BackendKind> {};

TEST_P(BrokenScenario, GivesSumosMessageWithinSecondsAndNoProcessLeft) {
  ScratchDir dir;
  SessionOptions so;
  so.backend = GetParam();
  test::expect_broken_scenario_reported(so, dir.path(), 10.0);
  EXPECT_EQ(test::child_processes(), 0);
}

INSTANTIATE_TEST_SUITE_P(Backends, BrokenScenario, ::testing::Values(BackendKind::kLibsumo, BackendKind::kLibtraci),
                         [](const auto& p) { return to_string(p.param); });

// The racer-sumo executable end to end: the README demo command, and --force.
TEST(SumoCli, PlatoonCommandWritesOutputsAndNeverOverwritesWithoutForce) {
  ScratchDir dir;
  const auto model = dir.path() / "ovrv.json";
  save_model(model, OvrvModel(test::stable_ovrv()), nlohmann::json::object(), Overwrite::kYes);
  const auto out = dir.path() / "out";
  const std::string cmd = std::string(RACER_SUMO_CLI) + " platoon --model " + model.string() +
                          " --vehicles 10 --leader dip --duration 40 --start 5 --out " + out.string();
  ASSERT_EQ(std::system((cmd + " > " + (dir.path() / "log1").string() + " 2>&1").c_str()), 0);
  const auto metrics = nlohmann::json::parse(read_file(out / "metrics.json"));
  EXPECT_EQ(metrics["collisions"], 0);
  EXPECT_EQ(metrics["followers"], 10);
  const std::string csv = read_file(out / "trajectory.csv");
  EXPECT_EQ(csv.rfind("time_s,vehicle,role,position_m,speed_mps", 0), 0u);
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 1 + 11 * 401);
  const int again = std::system((cmd + " > " + (dir.path() / "log2").string() + " 2>&1").c_str());
  EXPECT_EQ(WEXITSTATUS(again), 2);
  EXPECT_NE(read_file(dir.path() / "log2").find("exists"), std::string::npos) << read_file(dir.path() / "log2");
  EXPECT_EQ(std::system((cmd + " --force > /dev/null 2>&1").c_str()), 0);
}

}  // namespace
}  // namespace racer::sumo
