// Parity: the offline closed-loop evaluator in its SUMO-integrator mode and SUMO itself, driving one
// follower with the same model behind the same lead speeds, agree to 1e-6 m at every step. Both use
// racer::integrate_step(kSumoEuler), SUMO applies setSpeed in the next step, and both feed the model
// through the same envelope policy (eval/envelope.h), so the only differences left are
// floating-point rounding. Covered: OVRV, and learned window models (RACER, racer-m) under an
// envelope the run leaves, behind a synthetic and a real lead, and the streaming
// racer-s with its carried state.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <optional>

#include <gtest/gtest.h>

#include "eval/closed_loop.h"
#include "eval/envelope.h"
#include "models/net_monotone.h"
#include "runtime/model_file.h"
#include "runtime/net_model.h"
#include "runtime/net_test_util.h"
#include "runtime/support_blend.h"
#include "study/study.h"
#include "sumo_test_util.h"

namespace racer::sumo {
namespace {

using test::ScratchDir;

// Runs the lead profile through SUMO and through closed_loop; returns the worst spacing and speed
// differences over the simulated rows.
// set_speed: the offline loop's copy of the controller's set-speed rule (the platoon road's).
std::pair<double, double> parity(const LeaderProfile& profile, const CarFollowingModel& model, const std::filesystem::path& dir,
                                 int warmup_rows, const Envelope& envelope = {},
                                 const std::optional<SetSpeedControl>& set_speed = std::nullopt,
                                 double max_speed = VehicleTypeSpec{}.max_speed) {
  PlatoonOptions o;
  o.common = test::common_options(dir);
  o.common.type.max_speed = max_speed;
  o.common.envelope = envelope;
  o.followers = 1;
  o.profile = profile;
  o.warmup_s = warmup_rows * 0.1;
  const StudyResult r = run_platoon(&model, o);
  EXPECT_EQ(r.metrics["fallbacks"], 0);
  const VehicleTrace& f = r.traces.at(1);
  // The offline trajectory: the same lead speeds, and as "true history" the rows SUMO drove during
  // the warm-up (from then on closed_loop simulates on its own).
  Trajectory d;
  d.source = "parity";
  d.dt = 0.1;
  for (std::size_t k = 0; k < profile.speed.size(); ++k) {
    d.t.push_back(0.1 * static_cast<double>(k));
    d.vl.push_back(profile.speed[k]);
    const bool warm = k < static_cast<std::size_t>(warmup_rows);
    d.v.push_back(warm ? f.v[k] : 0.0);
    d.s.push_back(warm ? f.s[k] : 1.0);
  }
  ClosedLoopOptions co;
  co.integrator = Integrator::kSumoEuler;
  co.min_warmup = warmup_rows;
  co.keep_trace = true;
  co.envelope = EnvelopePolicy(envelope);
  co.set_speed = set_speed;
  const std::vector<double> a_target(d.size(), std::numeric_limits<double>::quiet_NaN());
  const ClosedLoopResult off = closed_loop(model, d, a_target, 0, d.size(), co);
  EXPECT_EQ(off.nonfinite_accel, 0u);
  EXPECT_EQ(off.trace.size(), d.size());
  double ds = 0.0, dv = 0.0;
  for (std::size_t k = static_cast<std::size_t>(warmup_rows); k < off.trace.size(); ++k) {
    ds = std::max(ds, std::abs(off.trace[k].s - f.s[k]));
    dv = std::max(dv, std::abs(off.trace[k].v - f.v[k]));
  }
  // The offline loop saw the same states outside the envelope as SUMO's controller clamped.
  // (SUMO's controller also reads the last row, whose command acts after the run: one call more.)
  if (envelope.from_model) {
    const auto sumo_clamped = r.metrics["envelope_clamped"]["any"].get<std::size_t>();
    EXPECT_GT(off.envelope_clamped, 20u);
    EXPECT_GE(sumo_clamped, off.envelope_clamped);
    EXPECT_LE(sumo_clamped, off.envelope_clamped + 1);
  }
  return {ds, dv};
}

// A learned window model of `kind` (racer: LSTM over the window incl. the current state; racer-m:
// past-only, sign-constrained), random weights on racer-m's sign pattern with the output bias set
// so that a = 0 at (s 20 m, v 9 m/s, r 0): a following law with an equilibrium, whatever the
// seed. Saved with `envelope` in its meta and loaded back, as racer-sumo loads it.
LoadedModel window_model(const std::string& kind, const std::filesystem::path& dir, const Envelope& envelope) {
  NetSpec spec = racer::test::small_spec(1, 16, 10, 16, 16, kind == "racer");
  spec.monotone = kind == "racer-m";
  NetWeights w = racer::test::random_weights(spec, 11);
  sign_initial_weights(w);
  const NetModel raw(kind, spec, w);
  const std::vector<CfState> nominal(static_cast<std::size_t>(raw.history_length()), CfState{20.0, 9.0, 9.0});
  w.out_b(0) -= raw.acceleration(nominal);
  const auto file = dir / (kind + ".json");
  nlohmann::json env = envelope.to_json();
  env.erase("from_model");
  save_model(file, NetModel(kind, spec, w), {{"envelope", env}}, Overwrite::kYes);
  return load_model(file);
}

// Tight enough that the follower leaves it (and the policy clamps) during the runs.
Envelope parity_envelope() {
  Envelope e;
  e.s_min = 8.0;
  e.s_max = 40.0;
  e.v_min = 6.0;
  e.v_max = 12.0;
  e.r_min = -1.5;
  e.r_max = 1.5;
  e.from_model = true;
  return e;
}

LeaderProfile synthetic_lead() {
  DisturbanceSpec d;
  d.kind = Disturbance::kSinusoid;
  d.base_speed = 9.0;
  d.amplitude = 4.0;
  d.period_s = 20.0;
  d.start_s = 3.0;
  d.duration_s = 90.0;
  return builtin_profile(d, 0.1);
}

class LearnedParity : public ::testing::TestWithParam<std::string> {};

TEST_P(LearnedParity, SyntheticLeadAgreesToMicrometresUnderTheEnvelopePolicy) {
  ScratchDir dir;
  const LoadedModel m = window_model(GetParam(), dir.path(), parity_envelope());
  const Envelope e = Envelope::from_meta(m.meta, "model");
  const auto [ds, dv] = parity(synthetic_lead(), *m.model, dir.path(), 12, e);
  EXPECT_LT(ds, 1e-6);
  EXPECT_LT(dv, 1e-9);
}

TEST_P(LearnedParity, RealLeadAgreesToMicrometresUnderTheEnvelopePolicy) {
  const std::filesystem::path file =
      std::filesystem::path(RACER_SHARED_DATA) / "openacc_zalazone" / "dyn_p01_S_pos2_BMW_I3.csv";
  if (!std::filesystem::exists(file)) GTEST_SKIP() << "real data not found at " << file;
  ScratchDir dir;
  const LoadedModel m = window_model(GetParam(), dir.path(), parity_envelope());
  const Envelope e = Envelope::from_meta(m.meta, "model");
  const auto [ds, dv] = parity(profile_from_file(file, 0.1), *m.model, dir.path(), 12, e);
  EXPECT_LT(ds, 1e-6);
  // A network runs in fp32: a state that differs from the offline one in its last double bits can
  // round to a neighbouring float, a 1e-7 relative step of that input, and behind the real lead's
  // ~550 s the speeds drift apart by a few 1e-9 m/s (measured 5.8e-9); OVRV, in double, stays at 1e-9.
  EXPECT_LT(dv, 1e-7);
}

INSTANTIATE_TEST_SUITE_P(Models, LearnedParity, ::testing::Values("racer", "racer-m"),
                         [](const auto& p) { return p.param == "racer" ? std::string("racer") : std::string("racer_m"); });

// A blended model (runtime/support_blend.h): racer-m with its car's ACC law where its support ends.
// The support holds only the slow half of the states the run visits, so the car crosses the
// support's edge and its ramps back and forth; offline and SUMO still agree step for step (the
// blend is inside the model, which both feed the true state).
TEST(SumoParity, BlendedModelAgreesToMicrometresAcrossItsSupportsEdge) {
  ScratchDir dir;
  const LoadedModel net = window_model("racer-m", dir.path(), parity_envelope());
  SupportBlend b;
  b.physics.T = 1.4;
  b.physics.s0 = 4.0;
  b.physics.k_s = 0.2;
  b.physics.k_v = 0.5;
  b.physics.v_set = 20.0;
  b.band = 0.3;
  b.envelope = parity_envelope();
  std::vector<double> v, z;
  for (double speed = 4.0; speed <= 9.0; speed += 0.05)
    for (double gap_error = -2.0; gap_error <= 2.0; gap_error += 0.25) {
      v.push_back(speed);
      z.push_back(b.physics.k_s * gap_error);
    }
  const auto ramps = SupportBlend::ramps(b.physics, b.band);
  SupportGridSpec grid;
  grid.min_count = 1;
  b.support = SupportGrid::from_samples(grid, v, z, ramps[0], ramps[1]);
  const SupportBlendModel blended(net.model->clone(), b);
  const auto file = dir.path() / "blended.json";
  save_model(file, blended, net.meta, Overwrite::kYes);
  const LoadedModel m = load_model(file);
  ASSERT_TRUE(m.model->defined_everywhere());
  const auto [ds, dv] = parity(synthetic_lead(), *m.model, dir.path(), 12);
  EXPECT_LT(ds, 1e-6);
  EXPECT_LT(dv, 1e-7);
  // The run did cross the edge: the learned part had authority on some steps and not on others.
  PlatoonOptions o;
  o.common = test::common_options(dir.path() / "shares");
  o.followers = 1;
  o.profile = synthetic_lead();
  o.warmup_s = 1.2;
  const StudyResult r = run_platoon(m.model.get(), o);
  const double learned = r.metrics["drivers"]["learned_share"].get<double>();
  EXPECT_GT(learned, 0.05);
  EXPECT_LT(learned, 0.95);
  EXPECT_GT(r.metrics["drivers"]["own_physics_share"].get<double>(), 0.05);
}

// The set-speed rule (eval/set_speed.h) in both: a strongly spacing-controlled OVRV of a vType
// whose maxSpeed is 15 m/s (so the lane's limit for it, its set speed, is 15) behind a lead that
// speeds up from 9 to 14.5 m/s at 2.5 m/s^2. Near 15 m/s the model wants more than the rule's
// 0.4 (15 - v); the controller caps it, and the offline loop given the same rule (v_set 15, the
// vType's 2.6 / 4.5 m/s^2, the default gain, look-ahead and band) drives the same trajectory.
TEST(SumoParity, TheSetSpeedCapAgreesToMicrometres) {
  ScratchDir dir;
  auto model = test::ovrv_through_file(dir.path(), OvrvParams{0.6, 0.8, 5.0, 1.2});
  LeaderProfile lead;
  lead.source = "ramp 9 -> 14.5 m/s at 2.5 m/s^2";
  for (int k = 0; k < 400; ++k) lead.speed.push_back(std::clamp(9.0 + 2.5 * 0.1 * (k - 30), 9.0, 14.5));
  SetSpeedControl c;
  c.v_set = 15.0;
  c.accel_max = 2.6;
  c.decel_max = 4.5;
  const auto [ds, dv] = parity(lead, *model, dir.path(), 12, {}, c, 15.0);
  EXPECT_LT(ds, 1e-6);
  EXPECT_LT(dv, 1e-9);
  // The cap did bind: without it offline, the two part.
  const auto [ds_off, dv_off] = parity(lead, *model, dir.path() / "uncapped", 12, {}, std::nullopt, 15.0);
  EXPECT_GT(ds_off, 0.1);
  EXPECT_GT(dv_off, 0.01);
}

TEST(SumoParity, SyntheticLeadAgreesToMicrometres) {
  ScratchDir dir;
  auto model = test::ovrv_through_file(dir.path(), OvrvParams{0.08, 0.4, 5.0, 1.2});  // the unstable one: it moves more
  DisturbanceSpec d;
  d.kind = Disturbance::kSinusoid;
  d.amplitude = 6.0;
  d.period_s = 15.0;
  d.start_s = 3.0;
  d.duration_s = 90.0;
  const auto [ds, dv] = parity(builtin_profile(d, 0.1), *model, dir.path(), 10);
  EXPECT_LT(ds, 1e-6);
  EXPECT_LT(dv, 1e-9);
}

TEST(SumoParity, RealLeadTrajectoryAgreesToMicrometres) {
  const std::filesystem::path file =
      std::filesystem::path(RACER_SHARED_DATA) / "openacc_zalazone" / "dyn_p01_S_pos2_BMW_I3.csv";
  if (!std::filesystem::exists(file)) GTEST_SKIP() << "real data not found at " << file;
  ScratchDir dir;
  auto model = test::ovrv_through_file(dir.path());
  LeaderProfile p = profile_from_file(file, 0.1);
  const auto [ds, dv] = parity(p, *model, dir.path(), 10);
  EXPECT_LT(ds, 1e-6);
  EXPECT_LT(dv, 1e-9);
}

// A streaming network (racer-s) whose monotone X_phy path holds a smooth, OVRV-like law (a rises
// with s and r, falls with v) and whose LSTM and sequence branch are random but weak: a controller
// that keeps one follower on the road, carrying a state that matters.
std::unique_ptr<CarFollowingModel> streaming_through_file(const std::filesystem::path& dir) {
  NetSpec spec = racer::test::small_spec(2, 16, 10, 4, 4, false);
  spec.monotone = true;
  spec.streaming = true;
  NetWeights w = racer::test::random_weights(spec, 5);
  w.phy_W << -1.0, 0.0, 0.0,  //
      0.0, 1.0, 0.0,          //
      0.0, 0.0, 1.0,          //
      -0.5, 0.5, 0.5;
  w.phy_b.setZero();
  w.merge_W.leftCols(4) *= 0.2;  // the sequence branch's half: random, weak
  w.merge_W.rightCols(4) = 0.5 * Eigen::MatrixXd::Identity(4, 4);
  w.merge_b.setZero();
  w.out_W << 0.5, 0.5, 0.5, 0.25;
  w.out_b.setZero();
  const auto file = dir / "racer_s.json";
  save_model(file, NetModel("racer-s", spec, std::move(w)), nlohmann::json::object(), Overwrite::kYes);
  return load_model(file).model;
}

TEST(SumoParity, StreamingNetworkCarriesItsStateStepForStep) {
  // The controller starts the state from the warm-up rows and advances it while SUMO steps (on its
  // background thread); the evaluator does the same in its own loop. Same trajectory.
  ScratchDir dir;
  const auto model = streaming_through_file(dir.path());
  ASSERT_TRUE(model->recurrent());
  DisturbanceSpec d;
  d.kind = Disturbance::kSinusoid;
  d.amplitude = 4.0;
  d.period_s = 12.0;
  d.start_s = 3.0;
  d.duration_s = 60.0;
  const auto [ds, dv] = parity(builtin_profile(d, 0.1), *model, dir.path(), model->history_length());
  EXPECT_LT(ds, 1e-6);
  EXPECT_LT(dv, 1e-9);
}

}  // namespace
}  // namespace racer::sumo
