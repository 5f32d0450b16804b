// The controller's SUMO-free parts: history windows, envelope clamping, the batched call, the
// integrator, the NaN guard and a streaming model's per-vehicle state.
#include <cmath>
#include <limits>

#include <gtest/gtest.h>

#include "common/error.h"
#include "control/controller.h"
#include "eval/envelope.h"
#include "control/vehicle_state.h"
#include "eval/closed_loop.h"
#include "eval/integrator.h"
#include "models/net_monotone.h"
#include "models/ovrv.h"
#include "runtime/net_model.h"
#include "runtime/net_test_util.h"

namespace racer::sumo {
namespace {

TEST(HistoryBuffer, PadsWithOldestThenSlides) {
  HistoryBuffer h(3);
  CfState w[3];
  h.push({10, 1, 2});
  h.window(w);
  EXPECT_EQ(w[0].s, 10);
  EXPECT_EQ(w[1].s, 10);
  EXPECT_EQ(w[2].s, 10);
  h.push({11, 1, 2});
  h.window(w);
  EXPECT_EQ(w[0].s, 10);
  EXPECT_EQ(w[1].s, 10);
  EXPECT_EQ(w[2].s, 11);
  for (double s : {12.0, 13.0, 14.0}) h.push({s, 1, 2});
  h.window(w);
  EXPECT_EQ(w[0].s, 12);
  EXPECT_EQ(w[1].s, 13);
  EXPECT_EQ(w[2].s, 14);
  EXPECT_EQ(h.latest().s, 14);
}

TEST(Envelope, FeedClampsSpacingSpeedAndRelativeSpeed) {
  Envelope e;
  e.s_max = 100;
  e.v_max = 30;
  e.r_min = -5;
  e.r_max = 5;
  const EnvelopePolicy p(e);
  const CfState c = p.feed({400.0, 35.0, 10.0});
  EXPECT_DOUBLE_EQ(c.s, 100.0);
  EXPECT_DOUBLE_EQ(c.v, 30.0);
  EXPECT_DOUBLE_EQ(c.r(), -5.0);
  const CfState inside = p.feed({20.0, 10.0, 12.0});
  EXPECT_DOUBLE_EQ(inside.s, 20.0);
  EXPECT_DOUBLE_EQ(inside.vl, 12.0);
  // The set speed is the driver's setting, not a state: it passes the clamp unchanged (a racer-phys
  // fed through its blend's envelope still reads the road's).
  EXPECT_DOUBLE_EQ(p.feed({400.0, 35.0, 10.0, 27.5}).set_speed, 27.5);
  EXPECT_TRUE(std::isnan(p.feed({20.0, 10.0, 12.0}).set_speed));
}

// The clamp defect of the controller before the policy (it clamped vl and v separately): below
// v_min the fed r = clamp(vl) - v_min grew with v at fixed r, so even racer-m commanded more
// acceleration the faster it drove, and a closing leader (v = 2, vl = 1, v_min = 4.7) was fed r = 0.
// Under the policy a racer-m (random weights on its sign pattern) keeps every RDC sign at low
// speeds, short and long gaps, inside and beyond the spacing bounds.
TEST(EnvelopePolicy, RacerMKeepsTheRdcSignsOutsideTheEnvelope) {
  NetSpec spec = test::small_spec(1, 8, 5, 8, 8, false);
  spec.monotone = true;
  NetWeights w = test::random_weights(spec, 7);
  sign_initial_weights(w);
  const NetModel m("racer-m", spec, w);
  Envelope e;
  e.s_min = 5;
  e.s_max = 90;
  e.v_min = 4.7;
  e.v_max = 32;
  e.r_min = -6;
  e.r_max = 6;
  const EnvelopePolicy p(e);
  // The commanded acceleration with a fixed history and the current state (s, v, r).
  auto a = [&](double s, double v, double r) {
    std::vector<CfState> win(static_cast<std::size_t>(m.history_length()), CfState{20.0, 8.0, 8.0});
    win.back() = {s, v, v + r};
    p.feed(win);
    return m.acceleration(win);
  };
  const double h = 1e-3;
  int checked = 0, moved = 0;
  for (double v : {0.5, 1.5, 2.5, 3.5, 10.0})
    for (double s : {3.0, 8.0, 60.0, 120.0})
      for (double r : {-8.0, -2.0, -0.5, 0.0, 1.0, 3.0}) {
        const double a0 = a(s, v, r);
        EXPECT_LE(a(s, v + h, r) - a0, 1e-12) << "da/dv > 0 at s=" << s << " v=" << v << " r=" << r;
        EXPECT_GE(a(s + h, v, r) - a0, -1e-12) << "da/ds < 0 at s=" << s << " v=" << v << " r=" << r;
        EXPECT_GE(a(s, v, r + h) - a0, -1e-12) << "da/dr < 0 at s=" << s << " v=" << v << " r=" << r;
        moved += a(s, v, r + h) != a0;
        checked += 3;
      }
  EXPECT_EQ(checked, 5 * 4 * 6 * 3);
  EXPECT_GT(moved, 20);  // r inside its range does move the command: the signs are not vacuous
  const CfState fed = p.feed({20.0, 2.0, 1.0});
  EXPECT_DOUBLE_EQ(fed.v, 4.7);
  EXPECT_DOUBLE_EQ(fed.r(), -1.0) << "a closing leader is fed as closing";
}

TEST(EnvelopePolicy, HandsOverOutsideAndTakesBackWithHysteresis) {
  Envelope e;
  e.s_min = 5;
  e.s_max = 90;
  e.v_min = 4.0;
  e.v_max = 30;
  const EnvelopePolicy p(e, {0.5, 1.0, 10});
  EXPECT_FALSE(p.hands_over({20.0, 10.0, 10.0}));
  EXPECT_TRUE(p.hands_over({20.0, 3.9, 4.0}));
  EXPECT_TRUE(p.hands_over({4.9, 10.0, 10.0}));
  EXPECT_TRUE(p.hands_over({20.0, 30.5, 30.0}));
  EXPECT_FALSE(p.hands_over({200.0, 10.0, 10.0}));   // far: fed s_max
  EXPECT_FALSE(p.hands_over({20.0, 10.0, 40.0}));    // r beyond its range: clamped
  EXPECT_EQ(describe_exits(envelope_exits(e, {4.0, 3.0, 3.0})), "s < s_min, v < v_min");
  EXPECT_EQ(p.hold_steps(25), 25);  // at least the model's history
  HandoverLatch latch;
  EXPECT_TRUE(latch.update(p, {20.0, 10.0, 10.0}, 10));
  EXPECT_FALSE(latch.update(p, {20.0, 3.9, 4.0}, 10));
  // Back inside but within the margin: still handed over, however long.
  for (int k = 0; k < 30; ++k) EXPECT_FALSE(latch.update(p, {20.0, 4.3, 4.3}, 10));
  // Inside the margin for 9 steps, one dip, then 10 steps: taken back at the 10th.
  for (int k = 0; k < 9; ++k) EXPECT_FALSE(latch.update(p, {20.0, 5.0, 5.0}, 10));
  EXPECT_FALSE(latch.update(p, {20.0, 4.2, 5.0}, 10));
  for (int k = 0; k < 9; ++k) EXPECT_FALSE(latch.update(p, {20.0, 5.0, 5.0}, 10));
  EXPECT_TRUE(latch.update(p, {20.0, 5.0, 5.0}, 10));
  EXPECT_FALSE(latch.handed_over());
}

TEST(Envelope, ReadsModelMetaAndRejectsBadRanges) {
  const auto meta = nlohmann::json::parse(R"({"envelope": {"s": [2, 80], "v": [0, 33]}})");
  const Envelope e = Envelope::from_meta(meta, "m.json");
  EXPECT_EQ(e.s_min, 2);
  EXPECT_EQ(e.s_max, 80);
  EXPECT_EQ(e.v_max, 33);
  EXPECT_EQ(e.r_max, Envelope{}.r_max);  // absent range keeps the default
  EXPECT_TRUE(e.from_model);
  EXPECT_FALSE(Envelope::from_meta(nlohmann::json::object(), "m.json").from_model);
  const auto bad = nlohmann::json::parse(R"({"training": {"envelope": {"s": [80, 2]}}})");
  try {
    Envelope::from_meta(bad, "m.json");
    FAIL() << "expected InputError";
  } catch (const InputError& err) {
    EXPECT_EQ(err.file(), "m.json");
    EXPECT_EQ(err.field(), "meta.training.envelope.s");
  }
}

// Counts batched calls and the batch size, and returns NaN for the vehicle at spacing 13.
class CountingModel final : public CarFollowingModel {
 public:
  std::string kind() const override { return "count"; }
  int history_length() const override { return 4; }
  double acceleration(std::span<const CfState> h) const override {
    return h.back().s == 13.0 ? std::numeric_limits<double>::quiet_NaN() : 0.1 * (h.back().s - h.front().s);
  }
  void acceleration_batch(std::span<const CfState> histories, std::span<double> out) const override {
    ++calls;
    last_batch = out.size();
    EXPECT_EQ(histories.size(), out.size() * 4);
    CarFollowingModel::acceleration_batch(histories, out);
  }
  nlohmann::json params_json() const override { return {}; }
  std::unique_ptr<CarFollowingModel> clone() const override { return std::make_unique<CountingModel>(*this); }
  mutable int calls = 0;
  mutable std::size_t last_batch = 0;
};

TEST(Controller, OneBatchedCallIntegratorAndNanGuard) {
  CountingModel model;
  ControllerOptions o;
  o.dt = 0.1;
  Controller ctl(model, o);
  std::vector<ControlledVehicle> vs(3);
  const double spacing[3] = {20.0, 13.0, 30.0};
  for (int i = 0; i < 3; ++i) {
    vs[i].history = HistoryBuffer(4);
    vs[i].history.push({spacing[i] - 1.0, 10.0, 10.0});
    vs[i].state = {spacing[i], 10.0, 11.0};
    vs[i].history.push(vs[i].state);
  }
  std::vector<ControlledVehicle*> ptrs{&vs[0], &vs[1], &vs[2]};
  std::vector<double> cmd(3);
  ctl.compute(ptrs, cmd);
  EXPECT_EQ(ctl.inference_calls(), 1u);
  // The clone inside the controller did the counting; the integration is what we can check here.
  double s = 20.0, v = 10.0;
  integrate_step(Integrator::kSumoEuler, 0.1, 0.1 * (20.0 - 19.0), 11.0, 11.0, s, v);
  EXPECT_DOUBLE_EQ(cmd[0], v);
  EXPECT_DOUBLE_EQ(cmd[0], 10.01);
  EXPECT_TRUE(std::isnan(cmd[1]));  // released by step()
  EXPECT_DOUBLE_EQ(cmd[2], 10.0 + 0.1 * 0.1 * 1.0);
}

// OVRV as a model that is not defined everywhere (a bare network's case): the controller clamps what
// it reads. (The law itself is fed its true state: test_accounting.cpp.)
class ClampedOvrv final : public CarFollowingModel {
 public:
  explicit ClampedOvrv(OvrvParams p) : law_(p) {}
  std::string kind() const override { return "test-clamped-ovrv"; }
  double acceleration(std::span<const CfState> h) const override { return law_.acceleration(h); }
  nlohmann::json params_json() const override { return {}; }
  std::unique_ptr<CarFollowingModel> clone() const override { return std::make_unique<ClampedOvrv>(*this); }

 private:
  OvrvModel law_;
};

TEST(Controller, CountsCallsWhoseCurrentStateWasClampedIntoTheEnvelope) {
  const ClampedOvrv model({0.1, 0.3, 5.0, 1.5});
  ControllerOptions o;
  o.envelope.s_min = 5.0;
  o.envelope.s_max = 60.0;
  o.envelope.v_min = 4.0;
  o.envelope.v_max = 30.0;
  Controller ctl(model, o);
  // inside; too close (s); too slow (v, and with it r); outside but without a leader (not counted).
  const CfState states[4] = {{20.0, 10.0, 10.5}, {3.0, 10.0, 10.0}, {20.0, 2.0, 2.0}, {80.0, 10.0, 10.0}};
  std::vector<ControlledVehicle> vs(4);
  std::vector<ControlledVehicle*> ptrs;
  for (int i = 0; i < 4; ++i) {
    vs[i].history = HistoryBuffer(1);
    vs[i].state = states[i];
    vs[i].has_leader = i < 3;
    vs[i].history.push(vs[i].state);
    ptrs.push_back(&vs[i]);
  }
  std::vector<double> cmd(4);
  ctl.compute(ptrs, cmd);
  EXPECT_EQ(ctl.model_calls(), 4u);
  EXPECT_EQ(ctl.clamped().s, 1u);
  EXPECT_EQ(ctl.clamped().v, 1u);
  EXPECT_EQ(ctl.clamped().any, 2u);
  const auto m = ctl.metrics_json();
  EXPECT_DOUBLE_EQ(m["envelope_clamped_fraction"].get<double>(), 0.5);
  EXPECT_EQ(m["model_calls"], 4);
}

TEST(Controller, SpeedNeverNegative) {
  OvrvModel model({1.0, 1.0, 5.0, 1.0});
  Controller ctl(model, ControllerOptions{});
  ControlledVehicle v;
  v.history = HistoryBuffer(1);
  v.state = {1.0, 0.5, 0.0};  // far too close: the law brakes hard
  v.history.push(v.state);
  std::vector<ControlledVehicle*> ptrs{&v};
  std::vector<double> cmd(1);
  ctl.compute(ptrs, cmd);
  EXPECT_EQ(cmd[0], 0.0);
  EXPECT_DOUBLE_EQ(v.accel, 1.0 * (1.0 - 5.0 - 0.5) + 1.0 * (0.0 - 0.5));
}

// A small random streaming network (racer-s) with realistic normalisation.
NetModel streaming_model(unsigned seed) {
  NetSpec spec = racer::test::small_spec(2, 8, 4, 5, 6, false);
  spec.monotone = true;
  spec.streaming = true;
  NetWeights w = racer::test::random_weights(spec, seed);
  project_monotone(w);
  return NetModel("racer-s", spec, std::move(w));
}

// The controller drives a streaming model's states exactly as the offline evaluator's
// RecurrentVehicle does (started from the history window at the first controlled step, then
// carried), with the advance overlapped or not, and a vehicle whose state the controller marks
// unstarted (a leader change, a step the model did not drive) starts afresh. Enough vehicles for the
// overlapped advance to come in several chunks (of 128), which the calling thread shares with the
// background one when it needs the states: every chunk must still be advanced exactly once.
TEST(Controller, CarriesARecurrentStatePerVehicleAsTheEvaluatorDoes) {
  const NetModel model = streaming_model(3);
  const std::size_t h = static_cast<std::size_t>(model.history_length());
  for (const bool overlap : {false, true}) {
    ControllerOptions o;
    o.overlap_state_advance = overlap;
    Controller ctl(model, o);
    const std::size_t n = 2 * 128 + 5, steps = 40;
    std::vector<ControlledVehicle> vs(n);
    std::vector<ControlledVehicle*> ptrs;
    std::vector<RecurrentVehicle> offline;
    std::vector<std::vector<CfState>> rows(n);
    for (std::size_t i = 0; i < n; ++i) {
      vs[i].history = HistoryBuffer(h);
      ptrs.push_back(&vs[i]);
      offline.emplace_back(model);
    }
    std::vector<double> cmd(n);
    for (std::size_t k = 0; k < steps; ++k) {
      for (std::size_t i = 0; i < n; ++i) {
        const double t = 0.1 * static_cast<double>(k);
        // (spacings 20-98 m: inside the default envelope, which the controller feeds through)
        vs[i].state = {20.0 + 0.3 * static_cast<double>(i) + std::sin(t), 12.0 + 0.5 * std::cos(t + static_cast<double>(i)), 12.3};
        vs[i].has_leader = true;
        vs[i].history.push(vs[i].state);
        rows[i].push_back(vs[i].state);
      }
      if (k == 25) {
        // As step() does at a leader change: vehicle 1 starts afresh.
        vs[1].recurrent_started = false;
        offline[1].restart();
      }
      if (k + 1 < h) continue;  // the warm-up fills the history first
      ctl.compute(ptrs, cmd);
      for (std::size_t i = 0; i < n; ++i) {
        const std::span<const CfState> window(rows[i].data() + rows[i].size() - h, h);
        ASSERT_EQ(vs[i].accel, offline[i].step(window)) << "vehicle " << i << " step " << k << " overlap " << overlap;
      }
    }
    ctl.finish_state_advance();
  }
}

}  // namespace
}  // namespace racer::sumo
