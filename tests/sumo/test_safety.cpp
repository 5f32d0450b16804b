// The driver layer (--safety sumo, control/safety.h) in real SUMO: a model that drives into its
// leader collides without it and never with it (every step SUMO changed the command counted as an
// intervention); a model outside its training envelope (one not defined everywhere) is handed to
// SUMO's model of the vType and taken back, once per excursion, by the policy's hysteresis. On a
// user's scenario: a vType that decides only every 1.0 s (actionStepLength) and a cut-in 3 m ahead
// at 30 m/s of a car whose own model may brake at 3 m/s^2 only, neither of which may collide.
#include <algorithm>
#include <cmath>
#include <fstream>
#include <memory>

#include <gtest/gtest.h>

#include "models/ovrv.h"
#include "sim/scenario.h"
#include "study/scenario_run.h"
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

// A straight 3 km road at 30 m/s (racer's own builder) with the routes and configuration a user
// would write beside it: the follower F of vType `acc_type`, the vehicles of `others`.
std::filesystem::path user_road(const std::filesystem::path& dir, const std::string& acc_type, const std::string& others) {
  StraightSpec spec;
  spec.length_m = 3000.0;
  spec.speed_limit = 30.0;
  build_straight(dir / "net", spec, VehicleTypeSpec{}, {}, "netconvert");
  std::ofstream(dir / "r.rou.xml") << "<routes>\n" << acc_type << "\n<route id=\"r\" edges=\"road\"/>\n" << others << "\n</routes>\n";
  std::ofstream(dir / "s.sumocfg") << "<configuration><input><net-file value=\"net/road.net.xml\"/><route-files value=\"r.rou.xml\"/>"
                                   << "</input><time><end value=\"60\"/><step-length value=\"0.1\"/></time></configuration>\n";
  return dir / "s.sumocfg";
}

ScenarioRunResult run_user_road(const std::filesystem::path& cfg, std::shared_ptr<const CarFollowingModel> model, Envelope env) {
  ScenarioRunOptions o;
  o.sumocfg = cfg;
  o.work_dir = cfg.parent_path() / "out";
  o.warn = [](const std::string&) {};
  o.note = [](const std::string&) {};
  o.record_trajectories = true;
  o.safety.mode = SafetyMode::kSumo;
  FleetEntry f;
  f.type = "acc";
  f.source = "test model";
  f.model = std::move(model);
  f.envelope = env;
  o.fleet.push_back(f);
  return run_scenario(o);
}

// SUMO applies its safe speed only at a vehicle's action steps, and warns that an action step longer
// than tau "may lead to collisions". The guard decides every step (safety.cpp), so it holds.
TEST(SumoSafety, AVTypeDecidingEverySecondBehindAHardBrakingLeadDoesNotCollide) {
  ScratchDir dir;
  const auto cfg = user_road(dir.path(),
                             R"(<vType id="acc" accel="2.6" decel="4.5" tau="0.5" actionStepLength="1.0" sigma="0"/>
<vType id="lead" accel="2.6" decel="9" emergencyDecel="9" sigma="0"/>)",
                             R"(<vehicle id="L" type="lead" route="r" depart="0" departSpeed="30"><stop lane="road_0" endPos="1200" duration="5"/></vehicle>
<vehicle id="F" type="acc" route="r" depart="1.5" departSpeed="30"/>)");
  // a = 0.01 (s + 200): about 2 m/s^2 whatever the gap, a model that drives into its leader.
  const auto model = std::make_shared<OvrvModel>(OvrvParams{0.01, 0.0, -200.0, 0.0});
  const ScenarioRunResult r = run_user_road(cfg, model, Envelope{});
  EXPECT_EQ(r.metrics["controlled_vehicles"], 1);
  EXPECT_EQ(r.metrics["collisions"], 0) << "(with the user's actionStepLength kept in the guard it collided)";
  EXPECT_GT(r.metrics["interventions"].get<int>(), 10) << "the guard braked it";
  EXPECT_GT(r.metrics["min_gap_m"].get<double>(), 0.0);
}

// A car cuts in 3 m ahead at 30 m/s and brakes at 9 m/s^2 to a stop. The follower's model was
// trained on gaps of 6 m and more, so it is handed over; its vType's own model (an IDM that may
// brake at 3 m/s^2) could not avoid the crash. The hand-over keeps the guard while the gap is
// below the trained ones, and SUMO's safe speed with the layer's 9 m/s^2 holds.
TEST(SumoSafety, ACutInAt3mAnd30mpsIsHandedOverUnderTheGuardAndDoesNotCollide) {
  ScratchDir dir;
  const auto cfg = user_road(dir.path(),
                             R"(<vType id="acc" carFollowModel="IDM" accel="2.6" decel="3" emergencyDecel="3" sigma="0" speedDev="0"/>
<vType id="cutter" accel="2.6" decel="9" emergencyDecel="9" sigma="0"/>)",
                             // F drives at 30 m/s from 0 s (front at 5 m + 30 m/s x (t - 0.1 s)): C's back is 3 m ahead of it.
                             R"(<vehicle id="F" type="acc" route="r" depart="0" departSpeed="30"/>
<vehicle id="C" type="cutter" route="r" depart="20" departSpeed="30" departPos="614" insertionChecks="none"><stop lane="road_0" endPos="669" duration="5"/></vehicle>)");
  Envelope env;
  env.s_min = 6.0;
  env.s_max = 120.0;
  env.v_min = 0.0;
  env.v_max = 45.0;
  env.from_model = true;
  const ScenarioRunResult r = run_user_road(cfg, std::make_shared<test::BareOvrv>(), env);
  const auto& m = r.metrics;
  EXPECT_EQ(m["collisions"], 0) << "(handed to its IDM, it collided)";
  EXPECT_GE(m["handovers"].get<int>(), 1);
  // The cut-in happened as staged: a gap of about 3 m at 30 m/s.
  ASSERT_EQ(r.traces.size(), 1u);
  const auto& tr = r.traces[0];
  double first_gap = -1.0;
  for (std::size_t k = 0; k < tr.t.size(); ++k) {
    if (std::isfinite(tr.s[k]) && tr.s[k] < 100.0) {
      first_gap = tr.s[k];
      EXPECT_NEAR(tr.v[k], 30.0, 0.5);
      break;
    }
  }
  EXPECT_NEAR(first_gap, 3.9, 1.0);
  EXPECT_GT(m["min_gap_m"].get<double>(), 0.0);
}

}  // namespace
}  // namespace racer::sumo
