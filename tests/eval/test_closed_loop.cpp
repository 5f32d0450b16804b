// The closed-loop evaluator against the PyTorch reference's protocol (numbers pinned from the
// reference's closed_loop() on the same data), the integrators, crashes, non-finite
// accelerations, model history, the one-step RMSE and the trace.
#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include <gtest/gtest.h>

#include "common/error.h"
#include "data/dataset.h"
#include "eval/closed_loop.h"
#include "eval/integrator.h"
#include "eval/rollout.h"
#include "eval/sim_data.h"
#include "models/ovrv.h"

namespace racer {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// The same 60 rows the reference numbers below were computed on.
Trajectory small_data() {
  Trajectory d;
  d.source = "test:small";
  d.dt = 0.1;
  for (int i = 0; i < 60; ++i) {
    d.t.push_back(i * 0.1);
    d.vl.push_back(10.0 + 2.0 * std::sin(0.3 * i));
    d.v.push_back(9.5 + 1.5 * std::sin(0.25 * i + 0.5));
    d.s.push_back(20.0 + 3.0 * std::cos(0.2 * i));
  }
  return d;
}

std::vector<double> forward_target(const Trajectory& d) {
  std::vector<double> a(d.size(), kNaN);
  for (std::size_t i = 0; i + 1 < d.size(); ++i) a[i] = (d.v[i + 1] - d.v[i]) / d.dt;
  return a;
}

// A model with a fixed output, and optionally a long history, to probe the protocol.
class ConstantModel final : public CarFollowingModel {
 public:
  ConstantModel(double a, int history) : a_(a), history_(history) {}
  std::string kind() const override { return "const"; }
  int history_length() const override { return history_; }
  double acceleration(std::span<const CfState> h) const override {
    seen_sizes.push_back(h.size());
    seen_first_v.push_back(h.front().v);
    return a_;
  }
  nlohmann::json params_json() const override { return {}; }
  std::unique_ptr<CarFollowingModel> clone() const override { return std::make_unique<ConstantModel>(a_, history_); }
  mutable std::vector<std::size_t> seen_sizes;
  mutable std::vector<double> seen_first_v;

 private:
  double a_;
  int history_;
};

TEST(Integrator, ParsesNamesAndRejectsOthers) {
  EXPECT_EQ(parse_integrator("paper"), Integrator::kPaperEuler);
  EXPECT_EQ(parse_integrator("sumo"), Integrator::kSumoEuler);
  EXPECT_EQ(to_string(Integrator::kPaperEuler), "paper");
  EXPECT_EQ(to_string(Integrator::kSumoEuler), "sumo");
  EXPECT_THROW(parse_integrator("rk4"), InputError);
}

TEST(ClosedLoop, MatchesTheReferenceProtocol) {
  const Trajectory d = small_data();
  const auto a = forward_target(d);
  const OvrvModel m(OvrvParams{0.12, 0.35, 4.0, 1.2});
  const ClosedLoopResult r = closed_loop(m, d, a, 5, 60);
  // From the reference's closed_loop(pred, d, a, lo=5, hi=60, L=10).
  EXPECT_NEAR(r.accel_rmse, 2.113240811321411, 1e-12);
  EXPECT_NEAR(r.speed_rmse, 0.9606786121394529, 1e-12);
  EXPECT_NEAR(r.spacing_rmse, 2.2285074989593916, 1e-12);
  EXPECT_NEAR(r.min_spacing, 17.05439546568162, 1e-12);
  EXPECT_EQ(r.steps, 45u);
  EXPECT_FALSE(r.crash);
  EXPECT_TRUE(std::isnan(r.crash_time_s));
  EXPECT_EQ(r.warmup, 10);
}

TEST(ClosedLoop, CrashIsTimedAndTheSimulationCarriesOn) {
  const Trajectory d = small_data();
  const auto a = forward_target(d);
  // Negative standstill gap: the follower closes in and runs into the leader.
  const OvrvModel m(OvrvParams{0.5, 0.1, -60.0, 0.5});
  const ClosedLoopResult r = closed_loop(m, d, a, 5, 60);
  EXPECT_TRUE(r.crash);
  EXPECT_NEAR(r.crash_time_s, 2.6, 1e-12);
  EXPECT_EQ(r.steps, 45u);  // not cut short by the crash
  EXPECT_NEAR(r.min_spacing, -91.26844842437708, 1e-9);
  EXPECT_NEAR(r.spacing_rmse, 70.19579895586662, 1e-9);
  EXPECT_NEAR(r.speed_rmse, 27.175880582397994, 1e-9);
  EXPECT_NEAR(r.accel_rmse, 19.126546477965586, 1e-9);
}

TEST(ClosedLoop, ReproducesDataMadeByTheSameLaw) {
  const OvrvParams p{0.08, 0.4, 4.0, 1.3};
  for (Integrator method : {Integrator::kPaperEuler, Integrator::kSumoEuler}) {
    const Trajectory d = testing::simulate_follower(
        [&](double s, double v, double vl) { return ovrv_acceleration(p.k1, p.k2, p.eta, p.tau, s, v, vl - v); },
        3000, 25.0, 15.0, method);
    const auto a = forward_target(d);
    ClosedLoopOptions o;
    o.integrator = method;
    const ClosedLoopResult r = closed_loop(OvrvModel(p), d, a, 0, d.size(), o);
    EXPECT_LT(r.spacing_rmse, 1e-9) << to_string(method);
    EXPECT_LT(r.speed_rmse, 1e-9);
    EXPECT_LT(r.accel_rmse, 1e-8);
    // With the other integrator the same law drifts away from the data: the choice matters.
    o.integrator = method == Integrator::kPaperEuler ? Integrator::kSumoEuler : Integrator::kPaperEuler;
    EXPECT_GT(closed_loop(OvrvModel(p), d, a, 0, d.size(), o).spacing_rmse, 1e-4);
  }
}

TEST(ClosedLoop, StepsByHandForBothIntegrators) {
  const Trajectory d = small_data();
  const auto a = forward_target(d);
  ClosedLoopOptions o;
  o.min_warmup = 1;
  o.keep_trace = true;
  const ClosedLoopResult paper = closed_loop(ConstantModel(1.0, 1), d, a, 0, 3, o);
  ASSERT_EQ(paper.trace.size(), 3u);
  // Row 1 from row 0: v' = v + a dt, s' = s + (vl - v) dt with the OLD speeds.
  EXPECT_NEAR(paper.trace[1].v, d.v[0] + 0.1, 1e-12);
  EXPECT_NEAR(paper.trace[1].s, d.s[0] + (d.vl[0] - d.v[0]) * 0.1, 1e-12);
  o.integrator = Integrator::kSumoEuler;
  const ClosedLoopResult sumo = closed_loop(ConstantModel(1.0, 1), d, a, 0, 3, o);
  // SUMO: positions move with the NEW speeds of both vehicles.
  EXPECT_NEAR(sumo.trace[1].s, d.s[0] + (d.vl[1] - (d.v[0] + 0.1)) * 0.1, 1e-12);
  EXPECT_NEAR(sumo.trace[2].s, sumo.trace[1].s + (d.vl[2] - (d.v[0] + 0.2)) * 0.1, 1e-12);
}

TEST(ClosedLoop, SpeedIsClampedAtZero) {
  Trajectory d = small_data();
  const auto a = forward_target(d);
  ClosedLoopOptions o;
  o.keep_trace = true;
  const ClosedLoopResult r = closed_loop(ConstantModel(-80.0, 1), d, a, 0, 30, o);
  // v = 10.07 at the last true row: 0.1 s of -80 m/s^2 leaves 2.07 m/s; the next step would reverse.
  EXPECT_NEAR(r.trace[10].v, d.v[9] - 8.0, 1e-12);
  for (std::size_t j = 11; j < 30; ++j) EXPECT_EQ(r.trace[j].v, 0.0);
}

TEST(ClosedLoop, NonFiniteAccelerationIsAppliedAsZeroAndCounted) {
  const Trajectory d = small_data();
  const auto a = forward_target(d);
  ClosedLoopOptions o;
  o.keep_trace = true;
  const ClosedLoopResult r = closed_loop(ConstantModel(kNaN, 1), d, a, 0, 40, o);
  EXPECT_EQ(r.nonfinite_accel, 30u);
  EXPECT_EQ(r.steps, 30u);
  for (std::size_t j = 10; j < 40; ++j) EXPECT_EQ(r.trace[j].v, d.v[9]);  // coasting at the last true speed
  EXPECT_TRUE(std::isfinite(r.spacing_rmse));
}

TEST(ClosedLoop, ModelReadsItsOwnSimulatedHistory) {
  const Trajectory d = small_data();
  const auto a = forward_target(d);
  const ConstantModel m(0.5, 15);
  const ClosedLoopResult r = closed_loop(m, d, a, 0, 30);
  EXPECT_EQ(r.warmup, 15);  // max(10, history_length())
  EXPECT_EQ(r.steps, 15u);
  ASSERT_EQ(m.seen_sizes.size(), 15u);
  for (std::size_t size : m.seen_sizes) EXPECT_EQ(size, 15u);
  EXPECT_EQ(m.seen_first_v[0], d.v[0]);  // first step: the true warm-up
  // Step j reads rows j-14 .. j. Over 40 rows the last step (j = 38) starts its window at row 24,
  // a simulated row: 10 steps of +0.5 m/s^2 after the last true speed (row 14).
  const ClosedLoopResult longer = closed_loop(m, d, a, 0, 40);
  EXPECT_NEAR(m.seen_first_v.back(), d.v[14] + 0.5 * 0.1 * 10, 1e-12);  // row 24 = row 14 + 10 steps
  EXPECT_EQ(longer.steps, 25u);
}

TEST(ClosedLoop, TooFewRowsIsAnInputError) {
  const Trajectory d = small_data();
  const auto a = forward_target(d);
  EXPECT_THROW(closed_loop(OvrvModel(OvrvParams{}), d, a, 0, 10), InputError);
  EXPECT_NO_THROW(closed_loop(OvrvModel(OvrvParams{}), d, a, 0, 11));
}

TEST(OneStep, IsZeroForTheTrueLawAndTheOffsetOtherwise) {
  const OvrvParams p{0.08, 0.4, 4.0, 1.3};
  const Trajectory d = testing::simulate_follower(
      [&](double s, double v, double vl) { return ovrv_acceleration(p.k1, p.k2, p.eta, p.tau, s, v, vl - v); }, 500,
      25.0, 15.0);
  const auto a = forward_target(d);
  EXPECT_LT(one_step_accel_rmse(OvrvModel(p), d, a, 0, d.size(), 1, 10), 1e-9);
  // An OVRV with eta 1 m larger predicts exactly k1 * 1 m/s^2 less everywhere.
  OvrvParams q = p;
  q.eta += 1.0;
  EXPECT_NEAR(one_step_accel_rmse(OvrvModel(q), d, a, 0, d.size(), 1, 10), p.k1, 1e-9);
}

TEST(Trace, CsvHasOneRowPerRowAndEmptyFieldsWhereUndefined) {
  const Trajectory d = small_data();
  const auto a = forward_target(d);
  ClosedLoopOptions o;
  o.keep_trace = true;
  const ClosedLoopResult r = closed_loop(OvrvModel(OvrvParams{}), d, a, 0, 20, o);
  const std::string csv = trace_csv(r.trace);
  EXPECT_EQ(csv.rfind("time_s,spacing_m,speed_mps,accel_mps2,true_spacing_m,true_speed_mps,true_accel_mps2,"
                      "lead_speed_mps\n",
                      0),
            0u);
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 21);
  // Row 0 is warm-up: no simulated acceleration (4th field empty); row 9 is the first step's.
  auto field = [&](std::size_t row, int column) {
    std::size_t pos = 0;
    for (std::size_t i = 0; i < row + 1; ++i) pos = csv.find('\n', pos) + 1;
    const std::string line = csv.substr(pos, csv.find('\n', pos) - pos);
    std::size_t start = 0;
    for (int c = 0; c < column; ++c) start = line.find(',', start) + 1;
    return line.substr(start, line.find(',', start) - start);
  };
  EXPECT_EQ(field(0, 3), "");
  EXPECT_EQ(field(0, 0), "0");
  EXPECT_FALSE(field(9, 3).empty());
  EXPECT_EQ(field(19, 3), "");  // the last row: its step would act after the data
  const nlohmann::json j = to_json(r);
  EXPECT_TRUE(j.at("crash_time_s").is_null());
  EXPECT_EQ(j.at("cl_steps"), 10);
}

}  // namespace
}  // namespace racer
