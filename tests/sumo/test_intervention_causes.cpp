// Why SUMO's safe speed bounded a command (Controller::InterventionCause, metrics
// drivers.interventions_by_cause): each bounded step gets exactly one cause, and the causes sum to
// the bounded steps. On the fake backend, where SUMO's change is scripted: a cut-in, the car's own
// lane change, a plain bound behind the same leader, a junction, a red light, the road ahead, an
// insertion.
#include <cmath>
#include <limits>
#include <string>

#include <gtest/gtest.h>

#include "control/controller.h"
#include "fake_backend.h"

namespace racer::sumo {
namespace {

// A gentle constant acceleration: the command is never what a test's SUMO gives, unless scripted.
class Creep final : public CarFollowingModel {
 public:
  std::string kind() const override { return "test-creep"; }
  double acceleration(std::span<const CfState>) const override { return 0.2; }
  nlohmann::json params_json() const override { return {}; }
  std::unique_ptr<CarFollowingModel> clone() const override { return std::make_unique<Creep>(*this); }
};

struct Drive {
  test::FakeBackend api;
  Controller ctl;
  Drive() : ctl(Creep{}, options()) {
    api.cars["ego"].speed = 20.0;
    api.cars["a"].speed = 20.0;
    api.cars["b"].speed = 15.0;
    api.cars["ego"].leader = {"a", 30.0 - 2.5};
    ctl.add(api, "ego");
  }
  static ControllerOptions options() {
    ControllerOptions o;
    o.safety.mode = SafetyMode::kSumo;
    o.guard_type = "guard";
    o.warn = [](const std::string&) {};
    return o;
  }
  // One control step, then SUMO moves the car: by the command, or `change` m/s slower (a bound).
  void step(double change = 0.0) {
    ctl.step(api);
    api.now += 0.1;
    api.cars["ego"].speed = api.cars["ego"].commanded - change;
  }
  // Past the insertion window, applied as commanded.
  void settle() {
    while (api.now < kCauseWindowS + 0.5) step();
  }
  std::size_t count(InterventionCause c) const { return ctl.driver_counts().by_cause[static_cast<std::size_t>(c)]; }
  // The bound of the last step, seen at this reading.
  void see() { step(); }
};

TEST(InterventionCauses, ACutInIsCountedAsCutIn) {
  Drive d;
  d.settle();
  d.api.cars["ego"].leader = {"b", 12.0 - 2.5};  // a closer car, the ego on its lane
  d.step(0.5);
  d.see();
  EXPECT_EQ(d.ctl.driver_counts().interventions, 1u);
  EXPECT_EQ(d.count(InterventionCause::kCutIn), 1u);
}

TEST(InterventionCauses, TheCarsOwnLaneChangeIsNotACutIn) {
  Drive d;
  d.settle();
  d.api.cars["ego"].lane = "road_1";             // it changed lanes on its edge
  d.api.cars["ego"].leader = {"b", 12.0 - 2.5};  // and so has a closer leader
  d.step(0.5);
  d.see();
  EXPECT_EQ(d.count(InterventionCause::kOwnLaneChange), 1u);
  EXPECT_EQ(d.count(InterventionCause::kCutIn), 0u);
}

TEST(InterventionCauses, APlainBoundBehindTheSameLeaderIsCarFollowingAndCausesSumToTheBoundedSteps) {
  Drive d;
  d.settle();
  for (int k = 0; k < 3; ++k) d.step(0.3);
  d.step();  // (the third bound is seen here)
  d.see();
  EXPECT_EQ(d.count(InterventionCause::kCarFollowing), 3u);
  const auto m = d.ctl.metrics_json();
  const auto& c = m["drivers"]["interventions_by_cause"];
  std::size_t sum = 0;
  for (std::size_t k = 0; k < kInterventionCauses; ++k) sum += c[to_string(static_cast<InterventionCause>(k))].get<std::size_t>();
  EXPECT_EQ(sum, m["drivers"]["safe_speed_bounded"].get<std::size_t>());
  EXPECT_EQ(sum, 3u);
  EXPECT_DOUBLE_EQ(c["car_following_share"].get<double>(), 1.0);
  EXPECT_DOUBLE_EQ(c["cut_in_share"].get<double>(), 0.0);
  // A change from a leader far behind the last one is not a cut-in (a cut-out).
  d.api.cars["ego"].leader = {"b", 60.0};
  d.step(0.5);
  d.see();
  EXPECT_EQ(d.count(InterventionCause::kCutIn), 0u);
  EXPECT_EQ(d.count(InterventionCause::kCarFollowing), 4u);
}

TEST(InterventionCauses, WhatTheLeaderDoesNotExplainIsAJunctionASignalOrTheRoadAhead) {
  Drive d;
  d.settle();
  d.api.cars["ego"].follow_speed = 1e9;  // behind its leader the guard would allow any speed
  d.api.cars["ego"].lane = ":j_0_0";     // on a junction
  d.step(0.5);
  d.see();
  EXPECT_EQ(d.count(InterventionCause::kMergeOrJunction), 1u);
  d.api.cars["ego"].lane = "next_0";
  d.api.cars["ego"].signal_distance = 20.0;  // a red light before the leader (at 30 m)
  d.api.cars["ego"].signal_state = 'r';
  d.step(0.5);
  d.see();
  EXPECT_EQ(d.count(InterventionCause::kSignal), 1u);
  d.api.cars["ego"].signal_state = 'G';  // green: the lane's end or a lower limit ahead
  d.step(0.5);
  d.see();
  EXPECT_EQ(d.count(InterventionCause::kRoadAhead), 1u);
  // Free road (no leader): the same, a red light ahead bounds it.
  d.api.cars["ego"].leader = {"", -1.0};
  d.api.cars["ego"].signal_distance = 300.0;
  d.api.cars["ego"].signal_state = 'r';
  d.step();
  d.step(0.5);
  d.see();
  // The two signal steps are signal stops, not interventions (a car stops at a red light whoever drives).
  EXPECT_EQ(d.ctl.driver_counts().signal_stops, 2u);
  EXPECT_EQ(d.ctl.driver_counts().interventions, 2u);
  const auto m = d.ctl.metrics_json();
  EXPECT_EQ(m["signal_stops"], 2u);
  EXPECT_EQ(m["drivers"]["signal_stop"], 2u);
  EXPECT_FALSE(m["drivers"]["interventions_by_cause"].contains("signal"));
  EXPECT_EQ(m["red_light_violations"], 0u);  // it never passed the light
}

TEST(InterventionCauses, AStopLinePassedOnRedIsAViolationAndOnGreenOrAfterStoppingIsNot) {
  Drive d;
  d.settle();
  auto& ego = d.api.cars["ego"];
  ego.signal_distance = 1.5;  // within a step's travel at 20 m/s
  ego.signal_state = 'r';
  d.step();
  ego.signal_distance = std::numeric_limits<double>::infinity();  // passed: none is next
  d.step();
  EXPECT_EQ(d.ctl.driver_counts().red_light_violations, 1u);
  // Green: passing is fine.
  ego.signal_distance = 1.5;
  ego.signal_state = 'G';
  d.step();
  ego.signal_distance = std::numeric_limits<double>::infinity();
  d.step();
  // Red but far ahead, and the next reading names another light (a reroute, not a crossing).
  ego.signal_distance = 80.0;
  ego.signal_state = 'r';
  d.step();
  ego.signal_tls = "other";
  ego.signal_distance = 60.0;
  d.step();
  EXPECT_EQ(d.ctl.driver_counts().red_light_violations, 1u);
  // Standing at the line on red, then teleported past it by SUMO (a jam): it covered nothing.
  ego.signal_tls = "tls";
  ego.signal_distance = 0.3;
  ego.speed = 0.0;
  d.ctl.step(d.api);
  ego.speed = 0.0;
  d.ctl.step(d.api);
  ego.signal_distance = std::numeric_limits<double>::infinity();
  d.ctl.step(d.api);
  EXPECT_EQ(d.ctl.driver_counts().red_light_violations, 1u);
  // The same right at the line (0 m: SUMO's reading of a car standing there; seen on highway).
  ego.signal_distance = 0.0;
  d.ctl.step(d.api);
  d.ctl.step(d.api);
  ego.signal_distance = std::numeric_limits<double>::infinity();
  d.ctl.step(d.api);
  EXPECT_EQ(d.ctl.driver_counts().red_light_violations, 1u);
  EXPECT_EQ(d.ctl.metrics_json()["red_light_violations"], 1u);
}

// racer caps its own command at a light that says stop (with --safety off SUMO's red-light rule
// does not hold a car standing at the line), counted as a signal stop: red always, yellow only
// where the car can stop at its decel.
TEST(InterventionCauses, ACommandStopsAtARedLightAndAtAYellowItCanStopFor) {
  test::FakeBackend api;
  auto& ego = api.cars["ego"];
  ego.leader = {"", -1.0};  // free road: the set-speed rule would start off
  ControllerOptions o;      // --safety off
  o.warn = [](const std::string&) {};
  Controller ctl(Creep{}, o);
  ctl.add(api, "ego");
  // One step from speed v, the light d ahead in state c; SUMO applies the command.
  auto step = [&](double v, double d, char c) {
    ego.speed = v;
    ego.signal_distance = d;
    ego.signal_state = c;
    ctl.step(api);
    return ego.commanded;
  };
  EXPECT_DOUBLE_EQ(step(0.0, 0.0, 'r'), 0.0) << "standing at the line on red: it stays";
  const double b = 4.5, dt = 0.1;
  const auto v_stop = [&](double d) { return -b * dt + std::sqrt(b * b * dt * dt + 2.0 * b * d); };
  EXPECT_NEAR(step(0.0, 0.0, 'r'), 0.0, 1e-12);
  // 20 m before a red light at 15 m/s: the fastest speed from which it stops at 4.5 m/s^2.
  EXPECT_NEAR(step(15.0, 20.0, 'r'), v_stop(20.0), 1e-9);
  // Yellow 20 m ahead at 13 m/s: it can stop at its decel (12.97 m/s would do): capped.
  EXPECT_NEAR(step(13.0, 20.0, 'y'), v_stop(20.0), 1e-9);
  // Yellow 3 m ahead at 15 m/s: it cannot stop at its decel, and passes as SUMO's cars do.
  EXPECT_GT(step(15.0, 3.0, 'y'), 14.9);
  // Green: not capped.
  EXPECT_GT(step(15.0, 3.0, 'G'), 14.9);
  // (Each staged speed differs from the last command, so those outcomes read as SUMO's changes;
  // the counting of an applied cap is checked from a standing start.)
  Controller again(Creep{}, o);
  again.add(api, "ego");
  ego.signal_distance = 0.0;
  ego.signal_state = 'r';
  ego.speed = 0.0;
  again.step(api);
  again.step(api);  // (SUMO applied the 0 m/s)
  const auto m = again.metrics_json();
  EXPECT_EQ(m["signal_stops"], 2u) << "the capped commands, one seen applied, one pending";
  EXPECT_EQ(m["drivers"]["signal_stop"], 2u);
  EXPECT_EQ(m["interventions"], 0u);
}

// A car standing at a stop of its route (a taxi waiting for its next request) is held there by
// SUMO whatever racer commands: a scheduled stop, neither an intervention nor a signal stop.
TEST(InterventionCauses, ACarHeldAtAStopOfItsRouteIsAScheduledStop) {
  Drive d;
  d.settle();
  d.api.cars["ego"].stopped = true;
  d.step(0.5);
  d.see();
  const auto m = d.ctl.metrics_json();
  EXPECT_EQ(m["scheduled_stops"], 1u);
  EXPECT_EQ(m["drivers"]["scheduled_stop"], 1u);
  EXPECT_EQ(m["interventions"], 0u);
  EXPECT_FALSE(m["drivers"]["interventions_by_cause"].contains("scheduled_stop"));
}

TEST(InterventionCauses, TheFirstSecondsAreInsertion) {
  Drive d;
  d.step(0.5);
  d.see();
  EXPECT_EQ(d.count(InterventionCause::kInsertion), 1u);
}

}  // namespace
}  // namespace racer::sumo
