// Who drove each controlled vehicle-step (Controller::DriverCounts, metrics "drivers"): every step
// the model is responsible for is exactly one of learned, own physics, free road, bounded by SUMO's
// safe speed, handed to SUMO, the interventions SUMO's next reading reveals reclassify the step whose
// command was changed, and the own-command share leaves free road out. A model defined everywhere
// (a physical law) is fed its true state and never handed over for leaving the envelope; a network
// still is. On a fake backend (no SUMO), then the driver layer with a law in SUMO.
#include <cmath>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "control/controller.h"
#include "fake_backend.h"
#include "models/net_monotone.h"
#include "models/ovrv.h"
#include "runtime/net_model.h"
#include "runtime/net_test_util.h"
#include "study/study.h"
#include "sumo_test_util.h"

namespace racer::sumo {
namespace {

// A learned model whose learned part has authority only at short gaps (share 1 below 50 m, 0.2
// beyond): a stand-in for a blend with its physics outside the training support. Counts the
// batched share calls.
class GatedModel final : public CarFollowingModel {
 public:
  std::string kind() const override { return "test-gated"; }
  bool learned() const override { return true; }
  double acceleration(std::span<const CfState> h) const override { return 0.05 * (h.back().s - 30.0); }
  void learned_shares(std::span<const CfState> current, std::span<double> out) const override {
    ++share_calls;
    last_share_batch = out.size();
    for (std::size_t i = 0; i < out.size(); ++i) out[i] = current[i].s < 50.0 ? 1.0 : 0.2;
  }
  nlohmann::json params_json() const override { return {}; }
  std::unique_ptr<CarFollowingModel> clone() const override { return std::make_unique<GatedModel>(*this); }
  static inline int share_calls = 0;
  static inline std::size_t last_share_batch = 0;
};

ControllerOptions guarded() {
  ControllerOptions o;
  o.safety.mode = SafetyMode::kSumo;
  o.guard_type = "guard";
  o.warn = [](const std::string&) {};
  return o;
}

std::size_t sum_of_classes(const nlohmann::json& d) {
  return d["learned"].get<std::size_t>() + d["own_physics"].get<std::size_t>() + d["free_road"].get<std::size_t>() +
         d["safe_speed_bounded"].get<std::size_t>() + d["signal_stop"].get<std::size_t>() + d["scheduled_stop"].get<std::size_t>() + d["handed_to_sumo"].get<std::size_t>();
}

// SUMO applies the last command exactly (the fake's speed is what it reads next).
void apply(test::FakeBackend& api, const std::string& id, double change = 0.0) {
  api.cars[id].speed = api.cars[id].commanded + change;
}

TEST(DriverAccounting, EveryStepIsOneClassAndAnInterventionReclassifiesTheStepItChanged) {
  test::FakeBackend api;
  api.cars["ego"].speed = 20.0;
  api.cars["a"].speed = 20.0;
  GatedModel::share_calls = 0;
  ControllerOptions o = guarded();
  o.envelope.s_min = 5.0;  // a gap below it hands this model (not defined everywhere) over
  Controller ctl(GatedModel{}, o);
  ctl.add(api, "ego");
  const auto at = [&](double s) { api.cars["ego"].leader = {"a", s - 2.5}; };

  at(30.0);
  ctl.step(api);  // 1: learned (share 1), its outcome still pending
  EXPECT_EQ(ctl.driver_counts().learned, 0u);
  EXPECT_EQ(ctl.metrics_json()["drivers"]["learned"], 1) << "a pending command counts as issued";
  apply(api, "ego");
  at(80.0);
  ctl.step(api);  // 2: own physics (share 0.2 < 0.5); 1 is learned for good
  EXPECT_EQ(ctl.driver_counts().learned, 1u);
  apply(api, "ego");
  api.cars["ego"].leader = {"", -1.0};
  ctl.step(api);  // 3: free road, applied
  apply(api, "ego");
  ctl.step(api);  // 4: free road, but SUMO's safe speed changes it (seen at 5)
  apply(api, "ego", -0.5);
  at(30.0);
  ctl.step(api);  // 5: learned; 4 becomes bounded
  EXPECT_EQ(ctl.driver_counts().interventions, 1u);
  EXPECT_EQ(ctl.driver_counts().free_road, 1u);
  apply(api, "ego");
  at(3.0);
  ctl.step(api);  // 6: below s_min: handed to SUMO
  EXPECT_EQ(ctl.vehicle("ego").mode, Mode::kHandedOver);

  const auto m = ctl.metrics_json();
  const auto& d = m["drivers"];
  EXPECT_EQ(d["learned"], 2);
  EXPECT_EQ(d["own_physics"], 1);
  EXPECT_EQ(d["free_road"], 1);
  EXPECT_EQ(d["safe_speed_bounded"], 1);
  EXPECT_EQ(d["handed_to_sumo"], 1);
  EXPECT_EQ(m["responsible_vehicle_steps"], 6);
  EXPECT_EQ(sum_of_classes(d), 6u);
  EXPECT_EQ(m["interventions"], 1);
  EXPECT_DOUBLE_EQ(d["learned_share"].get<double>(), 2.0 / 6.0);
  EXPECT_DOUBLE_EQ(d["free_road_share"].get<double>(), 1.0 / 6.0);
  EXPECT_DOUBLE_EQ(d["handed_to_sumo_share"].get<double>(), m["handover_share"].get<double>());
  // Own command: learned + own physics over the steps that had something to follow: free road out,
  // the free-road step SUMO bounded too (it had nothing to follow either).
  EXPECT_DOUBLE_EQ(m["own_command_share"].get<double>(), 3.0 / 4.0);
  // One batched share call per step the model was called in (1, 2, 5), none on free road.
  EXPECT_EQ(GatedModel::share_calls, 3);
}

TEST(DriverAccounting, OneShareCallPerStepForTheBatchAndPendingCommandsFlushAtRemove) {
  test::FakeBackend api;
  for (const char* id : {"x", "y", "z"}) api.cars[id].speed = 15.0;
  api.cars["lead"].speed = 15.0;
  api.cars["x"].leader = {"lead", 20.0};
  api.cars["y"].leader = {"x", 70.0};
  api.cars["z"].leader = {"y", 25.0};
  GatedModel::share_calls = 0;
  Controller ctl(GatedModel{}, guarded());
  for (const char* id : {"x", "y", "z"}) ctl.add(api, id);
  ctl.step(api);
  EXPECT_EQ(GatedModel::share_calls, 1);
  EXPECT_EQ(GatedModel::last_share_batch, 3u);
  auto d = ctl.metrics_json()["drivers"];
  EXPECT_EQ(d["learned"], 2);
  EXPECT_EQ(d["own_physics"], 1);  // y at 72.5 m
  EXPECT_EQ(ctl.driver_counts().learned + ctl.driver_counts().own_physics, 0u);  // all still pending
  ctl.remove("y");  // it left: its last command counts as issued
  EXPECT_EQ(ctl.driver_counts().own_physics, 1u);
  d = ctl.metrics_json()["drivers"];
  EXPECT_EQ(sum_of_classes(d), 3u);
  EXPECT_EQ(d["own_physics"], 1);
}

TEST(DriverAccounting, WithoutTheSafetyLayerTheOutcomeIsSeenAtTheNextReadingAndAllFreeRoadHasNoOwnCommandShare) {
  // (--safety off keeps the traffic rules, which may change a command: its class is known a step late.)
  test::FakeBackend api;
  api.cars["ego"].speed = 20.0;
  api.cars["ego"].leader = {"", -1.0};
  ControllerOptions o;
  o.warn = [](const std::string&) {};
  Controller ctl(OvrvModel({0.1, 0.3, 5.0, 1.5}), o);
  ctl.add(api, "ego");
  ctl.step(api);
  EXPECT_EQ(ctl.driver_counts().free_road, 0u) << "pending until the next reading";
  auto m = ctl.metrics_json();
  EXPECT_EQ(m["drivers"]["free_road"], 1u) << "a pending command counts as issued";
  EXPECT_TRUE(m["own_command_share"].is_null()) << "nothing to follow: the model never had the chance";
  EXPECT_DOUBLE_EQ(m["drivers"]["free_road_share"].get<double>(), 1.0);
  api.cars["a"].speed = 20.0;
  api.cars["ego"].leader = {"a", 30.0};
  api.cars["ego"].speed = api.cars["ego"].commanded;  // applied as given
  ctl.step(api);
  EXPECT_EQ(ctl.driver_counts().free_road, 1u);
  m = ctl.metrics_json();
  EXPECT_EQ(m["drivers"]["own_physics"], 1u) << "a physical law: its own physics drives";
  EXPECT_DOUBLE_EQ(m["own_command_share"].get<double>(), 1.0);
  EXPECT_DOUBLE_EQ(m["drivers"]["own_physics_share"].get<double>(), 0.5);
  EXPECT_EQ(m["interventions"], 0u);
}

// A small random window network: learned, not defined everywhere.
NetModel network() {
  NetSpec spec = racer::test::small_spec(1, 8, 5, 8, 8, false);
  spec.monotone = true;
  NetWeights w = racer::test::random_weights(spec, 7);
  sign_initial_weights(w);
  return NetModel("racer-m", spec, w);
}

TEST(DefinedEverywhere, ALawBelowTheEnvelopeIsFedItsTrueStateAndKeptANetworkIsHandedOver) {
  const OvrvParams p{0.1, 0.3, 5.0, 1.5};
  const OvrvModel law(p);
  const NetModel net = network();
  ASSERT_TRUE(law.defined_everywhere());
  ASSERT_FALSE(net.defined_everywhere());
  ControllerOptions o = guarded();
  o.envelope.s_min = 8.0;
  o.envelope.s_max = 60.0;
  o.envelope.from_model = true;
  for (const bool is_law : {true, false}) {
    test::FakeBackend api;
    api.cars["ego"].speed = 12.0;
    api.cars["a"].speed = 11.0;
    api.cars["ego"].leader = {"a", 4.0 - 2.5};  // 4 m: below s_min
    Controller ctl(is_law ? static_cast<const CarFollowingModel&>(law) : net, o);
    ctl.add(api, "ego");
    for (int k = 0; k < 3; ++k) {
      ctl.step(api);
      if (is_law) apply(api, "ego");  // (a handed-over car's "command" is SUMO's -1)
    }
    const auto& v = ctl.vehicle("ego");
    const auto m = ctl.metrics_json();
    if (is_law) {
      EXPECT_EQ(v.mode, Mode::kControlled);
      EXPECT_EQ(m["handovers"], 0);
      EXPECT_EQ(m["drivers"]["handed_to_sumo"], 0);
      EXPECT_EQ(api.cars["ego"].speed_mode, kGuardSpeedMode) << "still under SUMO's safe-speed bound";
      // Fed the true state (s = 4 m), not the clamped one (8 m).
      EXPECT_DOUBLE_EQ(v.accel, ovrv_acceleration(p.k1, p.k2, p.eta, p.tau, v.state.s, v.state.v, v.state.r()));
      EXPECT_DOUBLE_EQ(v.state.s, 4.0);
      EXPECT_EQ(m["envelope_clamped"]["any"], 0);
    } else {
      EXPECT_EQ(v.mode, Mode::kHandedOver);
      EXPECT_EQ(m["handovers"], 1);
      EXPECT_EQ(m["drivers"]["handed_to_sumo"], 3);
      // Closer than it was trained: handed over, but the guard's safe speed stays on (safety.h).
      EXPECT_EQ(api.cars["ego"].speed_mode, kGuardSpeedMode);
      EXPECT_TRUE(ctl.vehicle("ego").guarded_handover);
      // The gap back where a take-back may start (s_min + 1 m): SUMO's model of its vType drives
      // until the hold is over.
      api.cars["ego"].leader = {"a", 9.5 - 2.5};
      ctl.step(api);
      EXPECT_EQ(ctl.vehicle("ego").mode, Mode::kHandedOver);
      EXPECT_FALSE(ctl.vehicle("ego").guarded_handover);
      EXPECT_EQ(api.cars["ego"].speed_mode, kSpeedModeSumo);
      EXPECT_EQ(api.cars["ego"].commanded, -1.0);
      EXPECT_EQ(ctl.metrics_json()["handovers"], 1) << "one excursion, one hand-over";
    }
    EXPECT_EQ(sum_of_classes(m["drivers"]), 3u);
  }
}

TEST(DefinedEverywhere, ALawIsFedTheTrueStateAndANetworkTheClampedOne) {
  // compute() alone, a current state beyond s_max and below v_min.
  Envelope e;
  e.s_min = 5.0;
  e.s_max = 60.0;
  e.v_min = 4.0;
  ControllerOptions o;
  o.envelope = e;
  o.free_road_rule = false;  // the law's own command at s = 90 m (8.5 m/s^2), not the set-speed cap
  const OvrvParams p{0.1, 0.3, 5.0, 1.5};
  const OvrvModel law(p);
  const NetModel net = network();
  for (const bool is_law : {true, false}) {
    const CarFollowingModel& model = is_law ? static_cast<const CarFollowingModel&>(law) : net;
    Controller ctl(model, o);
    ControlledVehicle v;
    v.history = HistoryBuffer(static_cast<std::size_t>(model.history_length()));
    v.state = {90.0, 2.0, 3.0};
    v.has_leader = true;
    v.history.push(v.state);
    std::vector<ControlledVehicle*> ptrs{&v};
    std::vector<double> cmd(1);
    ctl.compute(ptrs, cmd);
    EXPECT_EQ(ctl.clamped().any, is_law ? 0u : 1u);
    if (is_law) {
      EXPECT_DOUBLE_EQ(v.accel, ovrv_acceleration(p.k1, p.k2, p.eta, p.tau, 90.0, 2.0, 1.0));
    }
  }
}

PlatoonOptions dip_below(const std::filesystem::path& dir, double v_min) {
  PlatoonOptions o;
  o.common = test::common_options(dir);
  o.common.safety.mode = SafetyMode::kSumo;
  o.common.envelope.v_min = v_min;
  o.common.envelope.from_model = true;
  o.followers = 3;
  DisturbanceSpec d;
  d.kind = Disturbance::kDip;
  d.base_speed = 14.0;
  d.amplitude = 10.0;
  d.rate = 2.0;
  d.start_s = 10.0;
  d.duration_s = 60.0;
  o.profile = builtin_profile(d, 0.1);
  o.warmup_s = 2.0;
  o.common.warn = [](const std::string&) {};
  return o;
}

TEST(SumoDefinedEverywhere, ALawDrivesItsWholeDipItselfAndTheClassesSumInSumo) {
  test::ScratchDir dir;
  const OvrvModel law(test::stable_ovrv());
  const StudyResult r = run_platoon(&law, dip_below(dir.path() / "law", 8.0));  // the dip goes down to 4 m/s
  EXPECT_EQ(r.metrics["collisions"], 0);
  EXPECT_EQ(r.metrics["handovers"], 0);
  EXPECT_EQ(r.metrics["handover_share"], 0.0);
  const auto& d = r.metrics["drivers"];
  EXPECT_EQ(sum_of_classes(d), r.metrics["responsible_vehicle_steps"].get<std::size_t>());
  EXPECT_GT(d["own_physics_share"].get<double>(), 0.9);
  EXPECT_EQ(d["learned"], 0);
  std::size_t slow = 0;
  for (std::size_t i = 1; i <= 3; ++i) {
    for (std::size_t k = 0; k < r.traces[i].mode.size(); ++k) {
      ASSERT_NE(r.traces[i].mode[k], 4) << r.traces[i].id;
      slow += r.traces[i].v[k] < 8.0;
    }
  }
  EXPECT_GT(slow, 30u) << "the dip did take the followers below v_min";
  // (The same law not defined everywhere is handed over there: test_safety.cpp.)
}

}  // namespace
}  // namespace racer::sumo
