// The per-step rules of the controller that `racer-sumo run` needs on multi-lane roads, on a fake
// backend (no SUMO): the leader-change rule (the window rebased to the new leader), the free-road
// rule, a streaming model's state under both, and the pieces of a run that need no simulation: the penetration draw, fuel densities,
// XML escaping.
#include <atomic>
#include <cmath>
#include <mutex>
#include <span>

#include <gtest/gtest.h>

#include "control/controller.h"
#include "control/vehicle_state.h"
#include "fake_backend.h"
#include "measure/emissions.h"
#include "models/acc.h"
#include "models/ovrv.h"
#include "sim/user_scenario.h"
#include "sim/xml.h"
#include "study/mixed.h"

namespace racer::sumo {
namespace {

TEST(LeaderChangeRule, RebaseKeepsOwnSpeedsAndIntegratesTheGapBackwards) {
  HistoryBuffer h(4);
  h.push({30.0, 20.0, 20.0});
  h.push({30.0, 21.0, 20.0});
  h.push({29.9, 22.0, 20.0});
  h.push({10.0, 22.0, 18.0});  // a car cut in: 10 m ahead at 18 m/s
  h.rebase_to_latest_leader(0.1);
  CfState w[4];
  h.window(w);
  // Newest row untouched; the leader's past speed is its current one; the spacing goes back by
  // s_k = s_{k+1} - (vl - v_{k+1}) dt with the follower's own past speeds.
  EXPECT_DOUBLE_EQ(w[3].s, 10.0);
  EXPECT_DOUBLE_EQ(w[3].vl, 18.0);
  EXPECT_NEAR(w[2].s, 10.0 - (18.0 - 22.0) * 0.1, 1e-12);
  EXPECT_NEAR(w[1].s, w[2].s - (18.0 - 22.0) * 0.1, 1e-12);
  EXPECT_NEAR(w[0].s, w[1].s - (18.0 - 21.0) * 0.1, 1e-12);
  for (int k = 0; k < 4; ++k) EXPECT_DOUBLE_EQ(w[k].vl, 18.0) << k;
  EXPECT_DOUBLE_EQ(w[0].v, 20.0);
  EXPECT_DOUBLE_EQ(w[1].v, 21.0);
  // A leader pulling away fast: the back-integrated spacing never goes below the floor.
  HistoryBuffer g(3);
  for (int k = 0; k < 3; ++k) g.push({5.0, 10.0, 10.0});
  g.push({1.0, 10.0, 40.0});
  g.rebase_to_latest_leader(0.1, 0.1);
  g.window(w);
  EXPECT_DOUBLE_EQ(w[0].s, 0.1);
  EXPECT_DOUBLE_EQ(w[1].s, 0.1);
}

TEST(FreeRoadRule, SetSpeedControlBoundedByTheVTypesAccelAndDecel) {
  EXPECT_NEAR(free_road_speed(20.0, 30.0, 2.6, 4.5, 0.4, 0.1), 20.26, 1e-12);    // 0.4 x 10 = 4 > 2.6: capped
  EXPECT_NEAR(free_road_speed(29.0, 30.0, 2.6, 4.5, 0.4, 0.1), 29.04, 1e-12);    // 0.4 x 1 = 0.4
  EXPECT_NEAR(free_road_speed(40.0, 30.0, 2.6, 4.5, 0.4, 0.1), 39.6, 1e-12);     // slows down at 4 m/s^2
  EXPECT_NEAR(free_road_speed(50.0, 30.0, 2.6, 4.5, 0.4, 0.1), 49.55, 1e-12);    // at most the decel
  EXPECT_DOUBLE_EQ(free_road_speed(0.0, 0.0, 2.6, 4.5, 0.4, 0.1), 0.0);
  double v = 0.0;
  for (int k = 0; k < 600; ++k) v = free_road_speed(v, 25.0, 2.6, 4.5, 0.4, 0.1);
  EXPECT_NEAR(v, 25.0, 1e-3);  // converges to the set speed without overshooting
}

// Records the window of its last call.
class WindowSpy final : public CarFollowingModel {
 public:
  std::string kind() const override { return "spy"; }
  int history_length() const override { return 4; }
  double acceleration(std::span<const CfState> h) const override {
    last.assign(h.begin(), h.end());
    ++calls;
    return 0.0;
  }
  nlohmann::json params_json() const override { return {}; }
  std::unique_ptr<CarFollowingModel> clone() const override { return std::make_unique<WindowSpy>(*this); }
  static inline std::vector<CfState> last;
  static inline int calls = 0;
};

TEST(ControllerStep, CutInRebasesTheWindowFreeRoadSkipsTheModelANewLeaderRebasesAgain) {
  test::FakeBackend api;
  api.cars["ego"].speed = 20.0;
  api.cars["a"].speed = 20.0;
  api.cars["b"].speed = 18.0;
  api.cars["ego"].leader = {"a", 30.0 - 2.5};  // getLeader's gap excludes minGap
  WindowSpy spy;
  WindowSpy::calls = 0;
  ControllerOptions o;
  Controller ctl(spy, o);
  ctl.add(api, "ego");
  EXPECT_EQ(api.cars["ego"].speed_mode, kSpeedModeRules);  // --safety off: the command, under the traffic rules
  for (int k = 0; k < 5; ++k) ctl.step(api);
  ASSERT_EQ(WindowSpy::last.size(), 4u);
  for (const auto& x : WindowSpy::last) EXPECT_DOUBLE_EQ(x.s, 30.0);
  EXPECT_FALSE(ctl.vehicle("ego").leader_changed);

  api.cars["ego"].leader = {"b", 10.0 - 2.5};  // b cuts in 10 m ahead
  ctl.step(api);
  EXPECT_TRUE(ctl.vehicle("ego").leader_changed);
  EXPECT_EQ(ctl.vehicle("ego").stats.leader_changes, 1u);
  ASSERT_EQ(WindowSpy::last.size(), 4u);
  EXPECT_DOUBLE_EQ(WindowSpy::last[3].s, 10.0);
  for (int k = 0; k < 3; ++k) {
    EXPECT_NEAR(WindowSpy::last[k].s, 10.0 + 0.2 * (3 - k), 1e-9) << k;  // closing at 2 m/s, backwards
    EXPECT_DOUBLE_EQ(WindowSpy::last[k].vl, 18.0) << k;
  }

  const int calls = WindowSpy::calls;
  api.cars["ego"].leader = {"", -1.0};  // b changed lanes: nobody within the look-ahead
  ctl.step(api);
  EXPECT_EQ(WindowSpy::calls, calls);  // the free-road rule drives, not the model
  EXPECT_TRUE(ctl.vehicle("ego").free_road);
  EXPECT_NEAR(api.cars["ego"].commanded, free_road_speed(20.0, 30.0, 2.6, 4.5, o.free_road_gain, 0.1), 1e-12);
  EXPECT_EQ(ctl.free_road_steps(), 1u);

  api.cars["ego"].leader = {"a", 50.0 - 2.5};  // a appears again, 50 m ahead
  ctl.step(api);
  EXPECT_TRUE(ctl.vehicle("ego").leader_changed);
  EXPECT_EQ(ctl.leader_changes(), 2u);
  for (const auto& x : WindowSpy::last) EXPECT_NEAR(x.vl, 20.0, 1e-12);  // not the virtual leader's 30 m/s
  EXPECT_NEAR(WindowSpy::last[0].s, 50.0, 1e-9);  // same speed as a: the gap was the same all along
  const auto& st = ctl.vehicle("ego").stats;
  EXPECT_EQ(st.steps, 8u);
  EXPECT_DOUBLE_EQ(st.min_gap_m, 10.0);
  EXPECT_NEAR(st.min_ttc_s, 10.0 / 2.0, 1e-12);
}

// A streaming model that records its calls: its state is the number of rows it has read, and it
// answers that count, so a carried state and a restarted one give different commands.
class StreamSpy final : public CarFollowingModel {
 public:
  std::string kind() const override { return "stream-spy"; }
  int history_length() const override { return 4; }
  double acceleration(std::span<const CfState>) const override { return 0.0; }
  std::size_t recurrent_size() const override { return 1; }
  void start_states(std::span<const CfState> windows, std::span<double* const> states) const override {
    const std::lock_guard<std::mutex> lock(mutex);
    starts += static_cast<int>(states.size());
    last_start.assign(windows.begin(), windows.end());
    for (double* st : states) *st = 3.0;  // the rows before the current one
  }
  void step_accelerations(std::span<const CfState>, std::span<const double* const> states,
                          std::span<double> out) const override {
    steps += static_cast<int>(states.size());
    for (std::size_t i = 0; i < states.size(); ++i) out[i] = 0.01 * *states[i];
  }
  void advance_states(std::span<const CfState>, std::span<double* const> states) const override {
    for (double* st : states) *st += 1.0;  // on the controller's background thread
  }
  nlohmann::json params_json() const override { return {}; }
  std::unique_ptr<CarFollowingModel> clone() const override { return std::make_unique<StreamSpy>(); }
  static inline std::mutex mutex;
  static inline std::vector<CfState> last_start;
  static inline std::atomic<int> starts{0}, steps{0};
};

TEST(ControllerStep, ARecurrentStateIsCarriedOnlyWhileTheModelDrivesStepAfterStep) {
  test::FakeBackend api;
  api.cars["ego"].speed = 20.0;
  api.cars["a"].speed = 20.0;
  api.cars["b"].speed = 18.0;
  api.cars["ego"].leader = {"a", 30.0 - 2.5};
  StreamSpy::starts = 0;
  StreamSpy::steps = 0;
  StreamSpy spy;
  Controller ctl(spy, ControllerOptions{});
  ctl.add(api, "ego");
  const auto accel = [&] {
    ctl.finish_state_advance();
    return ctl.vehicle("ego").accel;
  };
  ctl.step(api);  // started from its window (3 rows read), then stepped
  EXPECT_EQ(StreamSpy::starts, 1);
  EXPECT_NEAR(accel(), 0.03, 1e-12);
  for (int k = 0; k < 4; ++k) ctl.step(api);  // carried: 4, 5, 6, 7 rows read
  EXPECT_EQ(StreamSpy::starts, 1);
  EXPECT_EQ(StreamSpy::steps, 5);
  EXPECT_NEAR(accel(), 0.07, 1e-12);

  // A cut-in: the leader-change rule rebases the history, and the state starts again from it.
  api.cars["ego"].leader = {"b", 10.0 - 2.5};
  ctl.step(api);
  EXPECT_EQ(StreamSpy::starts, 2);
  EXPECT_NEAR(accel(), 0.03, 1e-12);
  {
    const std::lock_guard<std::mutex> lock(StreamSpy::mutex);
    ASSERT_EQ(StreamSpy::last_start.size(), 4u);
    EXPECT_DOUBLE_EQ(StreamSpy::last_start[3].s, 10.0);
    for (int k = 0; k < 3; ++k) EXPECT_DOUBLE_EQ(StreamSpy::last_start[k].vl, 18.0) << k;  // the rebased rows
  }
  ctl.step(api);
  EXPECT_NEAR(accel(), 0.04, 1e-12);

  // Free road: the model is not called, and the state is not carried over the gap.
  const int steps = StreamSpy::steps;
  api.cars["ego"].leader = {"", -1.0};
  ctl.step(api);
  EXPECT_EQ(StreamSpy::steps, steps);
  EXPECT_FALSE(ctl.vehicle("ego").recurrent_started);
  api.cars["ego"].leader = {"a", 50.0 - 2.5};
  ctl.step(api);
  EXPECT_EQ(StreamSpy::starts, 3);
  EXPECT_NEAR(accel(), 0.03, 1e-12);

  // Scripted for a step (e.g. a study's scripted phase), then controlled again: started afresh.
  ctl.set_mode("ego", Mode::kScripted);
  ctl.step(api);
  ctl.set_mode("ego", Mode::kControlled);
  ctl.step(api);
  EXPECT_EQ(StreamSpy::starts, 4);
  EXPECT_NEAR(accel(), 0.03, 1e-12);
}

TEST(Penetration, DrawIsFixedByIdAndSeedUniformAndNested) {
  EXPECT_EQ(penetration_draw("flow.17", 3), penetration_draw("flow.17", 3));
  EXPECT_NE(penetration_draw("flow.17", 3), penetration_draw("flow.17", 4));
  EXPECT_NE(penetration_draw("flow.17", 3), penetration_draw("flow.18", 3));
  int below20 = 0, below50 = 0, nested = 0;
  const int n = 20000;
  for (int i = 0; i < n; ++i) {
    const double u = penetration_draw("veh." + std::to_string(i), 11);
    ASSERT_GE(u, 0.0);
    ASSERT_LT(u, 1.0);
    below20 += u < 0.2;
    below50 += u < 0.5;
    nested += u < 0.2 && !(u < 0.5);
  }
  EXPECT_NEAR(below20 / double(n), 0.2, 0.015);
  EXPECT_NEAR(below50 / double(n), 0.5, 0.015);
  EXPECT_EQ(nested, 0);  // equipped at 20 % implies equipped at 50 %
}

TEST(Fuel, DensitiesFollowSumosVolumetricRule) {
  EXPECT_EQ(fuel_density_g_per_l("HBEFA3/PC_G_EU4"), 742.0);
  EXPECT_EQ(fuel_density_g_per_l("HBEFA3/PC_D_EU6"), 836.0);
  EXPECT_EQ(fuel_density_g_per_l("HBEFA3/HDV"), 836.0);
  EXPECT_EQ(fuel_density_g_per_l("PHEMlight5/PC_EU4_D"), 836.0);
  EXPECT_EQ(fuel_density_g_per_l("P_7_7"), 790.0);  // HBEFA 2.1
  // Totals over totals, by role, from trip records.
  std::vector<TripRecord> trips(3);
  trips[0] = {"a", "car", 0, 100, 100, 2000, 5, 0, 0, true, 150000.0, 470000.0, true};   // 150 g over 2 km
  trips[1] = {"b", "car", 0, 100, 100, 2000, 5, 0, 0, true, 100000.0, 310000.0, true};
  trips[2] = {"c", "car", 0, -1, 50, 1000, 2, 0, 0, false, 74200.0, 230000.0, true};
  const auto v = vehicle_fuel(trips, {{"car", "HBEFA3/PC_G_EU4"}}, false, [](const std::string& id) {
    return id == "a" ? std::string("controlled") : std::string("human");
  });
  ASSERT_EQ(v.size(), 3u);
  EXPECT_NEAR(v[0].fuel_l, 150.0 / 742.0, 1e-12);
  EXPECT_NEAR(v[0].fuel_l_per_100km(), 150.0 / 742.0 / 0.02, 1e-9);
  EXPECT_NEAR(v[0].co2_g_per_km(), 235.0, 1e-9);
  const auto j = fuel_json(v, {{"car", "HBEFA3/PC_G_EU4"}});
  EXPECT_EQ(j["by_role"]["human"]["vehicles"], 2);
  EXPECT_EQ(j["by_role"]["human"]["arrived"], 1);
  EXPECT_NEAR(j["by_role"]["human"]["fuel_l_per_100km"].get<double>(), (100.0 + 74.2) / 742.0 / 0.03, 1e-9);
  EXPECT_NEAR(j["by_role"]["all"]["co2_g_per_km"].get<double>(), (470.0 + 310.0 + 230.0) / 5.0, 1e-9);
  EXPECT_NEAR(j["by_role"]["human"]["mean_travel_time_s"].get<double>(), 100.0, 1e-12);  // arrived trips only
  EXPECT_NEAR(fleet_fuel_l_per_100km(j, "equipped"), v[0].fuel_l_per_100km(), 1e-9);   // "equipped" = the controlled here
  // --emissions.volumetric-fuel: fuel_abs is in ml.
  const auto ml = vehicle_fuel({trips[0]}, {{"car", "HBEFA3/PC_D_EU4"}}, true, [](const std::string&) { return std::string("x"); });
  EXPECT_NEAR(ml[0].fuel_l, 150.0, 1e-12);
  EXPECT_NEAR(ml[0].fuel_g, 150.0 * 836.0, 1e-9);
}

TEST(Xml, IdsAndPathsWithSpecialCharactersSurviveTheRoundTrip) {
  pugi::xml_document doc;
  auto v = doc.append_child("routes").append_child("vType");
  const std::string id = "a&b<c\"d e'f", path = "/tmp/x & y/<z>/\"q\" r.xml";
  set_attr(v, "id", id);
  set_attr(v, "file", path);
  set_attr(v, "accel", 2.6);
  const std::string text = xml_text(doc);
  EXPECT_NE(text.find("&amp;"), std::string::npos) << text;
  EXPECT_NE(text.find("&lt;"), std::string::npos) << text;
  EXPECT_NE(text.find("&quot;"), std::string::npos) << text;
  pugi::xml_document back;
  ASSERT_TRUE(back.load_string(text.c_str()));
  EXPECT_EQ(std::string(back.child("routes").child("vType").attribute("id").as_string()), id);
  EXPECT_EQ(std::string(back.child("routes").child("vType").attribute("file").as_string()), path);
  EXPECT_EQ(std::string(back.child("routes").child("vType").attribute("accel").as_string()), "2.6");
  // SUMO's own id rule, which racer checks for the types it creates.
  EXPECT_TRUE(is_valid_sumo_id("acc.v2-x"));
  for (const char* bad : {"", "a b", "a&b", "a<b", "a\"b", "a,b", "a;b", "a|b"}) EXPECT_FALSE(is_valid_sumo_id(bad)) << bad;
}

// --set-speed: with the road's set speed (the default of traffic studies) a car whose calibrated
// v_set is 15 m/s follows a far leader on a 30 m/s road up to the road's speed; with the model's
// it slows to 15 m/s behind that same leader. The free-road rule targets the road's speed either way.
TEST(Controller, TheAccsSetSpeedIsTheRoadsUnlessTheModelsIsAskedFor) {
  AccParams p;
  p.v_set = 15.0;
  const AccModel model(p);
  for (const bool road : {true, false}) {
    test::FakeBackend api;
    api.cars["ego"].speed = 20.0;
    api.cars["ego"].allowed = 30.0;
    api.cars["a"].speed = 30.0;
    api.cars["ego"].leader = {"a", 150.0 - 2.5};
    ControllerOptions o;
    o.set_speed_from_road = road;
    Controller ctl(model, o);
    ctl.add(api, "ego");
    ctl.step(api);
    const double want = road ? std::min(p.a_max, p.k_set * (30.0 - 20.0)) : std::max(-p.b_max, p.k_set * (15.0 - 20.0));
    EXPECT_NEAR(ctl.vehicle("ego").accel, want, 1e-9) << (road ? "road" : "model");
    EXPECT_EQ(ctl.metrics_json()["set_speed"], road ? "road" : "model");
  }
}


// The look-ahead (issue 25): a leader entering it used to switch the command in one step from the
// free-road rule's to the model's. A weakly spacing-controlled OVRV behind a leader seen from 260 m
// down to 120 m (0.5 m a step, the ego's speed held): behind a slow leader the model wants to brake
// (-2.9 m/s^2 at 200 m against the rule's +2.0), behind a fast one to accelerate beyond the rule
// (+3.1). Now the command changes by at most 0.06 m/s^2 a step, and as the gap shrinks it never
// rises; before, it jumped by 4.9 down and 1.1 up at the look-ahead.
TEST(Controller, TheCommandIsContinuousAndRationalWhereALeaderEntersTheLookAhead) {
  const OvrvModel model(OvrvParams{0.01, 0.3, 2.0, 1.5});
  for (const double vl : {10.0, 30.0}) {
    test::FakeBackend api;
    api.cars["ego"].speed = 25.0;
    api.cars["ego"].allowed = 30.0;
    api.cars["a"].speed = vl;
    ControllerOptions o;
    ASSERT_EQ(o.lookahead_m, 200.0);
    ASSERT_EQ(o.free_road_band_m, 50.0);
    Controller ctl(model, o);
    ctl.add(api, "ego");
    double last = std::nan(""), worst_step = 0.0, worst_rise = 0.0;
    std::size_t set_speed_steps = 0, model_steps = 0;
    for (double s = 260.0; s >= 120.0; s -= 0.5) {
      // getLeader sees nothing beyond the look-ahead; its gap excludes the minGap.
      api.cars["ego"].leader = s < o.lookahead_m ? LeaderReading{"a", s - 2.5} : LeaderReading{"", -1.0};
      api.cars["ego"].speed = 25.0;
      ctl.step(api);
      const double a = (api.cars["ego"].commanded - 25.0) / o.dt;
      if (std::isfinite(last)) {
        worst_step = std::max(worst_step, std::abs(a - last));
        worst_rise = std::max(worst_rise, a - last);
      }
      last = a;
      (ctl.vehicle("ego").driver == Driver::kFreeRoad ? set_speed_steps : model_steps) += 1;
    }
    EXPECT_LT(worst_step, 0.06) << "vl " << vl;
    EXPECT_LE(worst_rise, 1e-9) << "vl " << vl;
    // Behind the fast leader the rule's command is the smaller one all the way: it drives. Behind
    // the slow one the model takes over inside the band.
    EXPECT_EQ(model_steps == 0, vl > 25.0) << "vl " << vl << ": " << model_steps << " model steps";
    EXPECT_GT(set_speed_steps, 100u);
  }
}

}  // namespace
}  // namespace racer::sumo
