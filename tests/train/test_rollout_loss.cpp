// Rollout training (train/rollout_loss.h): the rollout on the tape is the evaluator's closed loop,
// its gradient is the central difference of its loss, the curriculum and the start draws are what
// they claim, and a trainer with rollouts on learns, stays deterministic and resumes bit for bit.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

#include "data/dataset.h"
#include "eval/closed_loop.h"
#include "models/net_monotone.h"
#include "models/physics_head.h"
#include "runtime/net_model.h"
#include "runtime/net_test_util.h"
#include "train/checkpoint.h"
#include "train/init.h"
#include "train/rollout_loss.h"
#include "train/trainer.h"
#include "train/weight_vector.h"
#include "train/windows.h"
#include "train_fixtures.h"

namespace racer {
namespace {

// Two LSTM layers, so the gradient also crosses a layer boundary; realistic normalisation.
NetSpec spec_for(bool sees_current, int seq_len = 4) { return test::small_spec(2, 6, seq_len, 5, 4, sees_current); }

NetWeights weights_for(const NetSpec& spec, std::uint64_t seed) {
  SeededRng rng(seed);
  return init_weights(spec, rng);
}

RolloutSet set_from(const Trajectory& tr, std::size_t n) {
  RolloutSet set;
  set.dt = tr.dt;
  set.s.assign(tr.s.begin(), tr.s.begin() + static_cast<std::ptrdiff_t>(n));
  set.v.assign(tr.v.begin(), tr.v.begin() + static_cast<std::ptrdiff_t>(n));
  set.vl.assign(tr.vl.begin(), tr.vl.begin() + static_cast<std::ptrdiff_t>(n));
  return set;
}

// racer-phys's head on the past-only net, with an envelope narrower than ovrv_trajectory's states,
// so rollouts run inside it, on its ramps and beyond.
NetSpec physics_spec_for(int seq_len = 4) {
  NetSpec spec = spec_for(false, seq_len);
  spec.seq_increments = true;  // between past rows
  spec.inc_std = {0.2, 0.05, 0.05, 0.06};
  spec.monotone = true;
  spec.physics = make_physics_head(0.2, 0.4, 4.0, 1.2, 0.5, {14, 20, -0.3}, {15.5, 24, 0.3});
  return spec;
}

// The same net on racer-phys's ACC head: ovrv_trajectory's states (v 14-15.5 m/s, s 20-24 m) sit
// around this law's equilibrium gap, and its set speed (15 m/s) binds on part of them.
NetSpec acc_physics_spec_for(int seq_len = 4) {
  NetSpec spec = physics_spec_for(seq_len);
  AccParams p;
  p.T = 1.2;
  p.s0 = 4.0;
  p.k_s = 0.2;
  p.k_v = 0.4;
  p.v_set = 15.0;
  spec.physics = make_acc_physics_head(p, 0.5, {14, 20, -0.3}, {15.5, 24, 0.3});
  return spec;
}

TEST(RolloutLoss, TheTapeRolloutIsTheEvaluatorsClosedLoop) {
  const Trajectory tr = test::ovrv_trajectory(600);
  const RolloutSet set = set_from(tr, tr.size());
  const std::vector<double> a_target = target_acceleration(tr, 1);
  // The LSTM reads the current row too, past rows only, the changes, (racer-s) carries its state,
  // or (racer-phys) reads the changes between past rows under its physics head.
  for (const int layout : {0, 1, 2, 3, 4, 5}) {
    const bool sees_current = layout == 0 || layout == 2;
    NetSpec spec = layout == 4 ? physics_spec_for() : layout == 5 ? acc_physics_spec_for() : spec_for(sees_current);
    if (layout == 2) {
      spec = test::increments_spec(2, 6, 4, 5, 4);
      spec.monotone = true;
      spec.inc_std = {0.2, 0.05, 0.05, 0.06};  // changes over 0.1 s of a smooth trajectory
    }
    spec.monotone = spec.monotone || layout == 3;
    spec.streaming = layout == 3;
    NetWeights w = weights_for(spec, 11);
    if (spec.monotone) project_monotone(w);
    const char* kinds[] = {"nn", "racer-past", "racer-mi", "racer-s", "racer-phys", "racer-phys"};
    const NetModel model(kinds[layout], spec, w, NetPrecision::kDouble);
    const std::vector<std::size_t> starts{20, 133, 400};
    // For racer-s far longer than the warm-up window: the state is carried, not re-read.
    const int K = layout == 3 ? 150 : 60;
    const RolloutTrajectory sim = rollout_trajectory(spec, w, set, starts, K);
    ClosedLoopOptions o;
    o.keep_trace = true;
    o.min_warmup = spec.history_length();  // the evaluator's first model call is at the start row
    for (std::size_t b = 0; b < starts.size(); ++b) {
      const std::size_t lo = starts[b] + 1 - static_cast<std::size_t>(spec.history_length());
      const ClosedLoopResult cl = closed_loop(model, tr, a_target, lo, starts[b] + K + 1, o);
      for (int k = 0; k < K; ++k) {
        const TraceRow& row = cl.trace[static_cast<std::size_t>(spec.history_length() + k)];
        ASSERT_NEAR(sim.s(k, static_cast<Eigen::Index>(b)), row.s, 1e-9) << "start " << starts[b] << " step " << k;
        ASSERT_NEAR(sim.v(k, static_cast<Eigen::Index>(b)), row.v, 1e-9) << "start " << starts[b] << " step " << k;
      }
    }
  }
}

TEST(RolloutLoss, TheSpeedClampMatchesTheEvaluatorToo) {
  // A net that brakes hard (output bias -6 m/s^2) reaches v = 0 within the rollout: the tape's
  // relu must hold it there exactly as integrate_step's clamp_v does.
  const Trajectory tr = test::ovrv_trajectory(400);
  const RolloutSet set = set_from(tr, tr.size());
  const std::vector<double> a_target = target_acceleration(tr, 1);
  const NetSpec spec = spec_for(false);
  NetWeights w = weights_for(spec, 4);
  w.out_b(0) = -6.0;
  const NetModel model("racer-past", spec, w, NetPrecision::kDouble);
  const std::vector<std::size_t> starts{30, 200};
  const int K = 60;  // 6 s: 15 m/s is gone after about 2.5 s
  const RolloutTrajectory sim = rollout_trajectory(spec, w, set, starts, K);
  ClosedLoopOptions o;
  o.keep_trace = true;
  o.min_warmup = spec.history_length();
  int stopped = 0;
  for (std::size_t b = 0; b < starts.size(); ++b) {
    const std::size_t lo = starts[b] + 1 - static_cast<std::size_t>(spec.history_length());
    const ClosedLoopResult cl = closed_loop(model, tr, a_target, lo, starts[b] + K + 1, o);
    for (int k = 0; k < K; ++k) {
      const TraceRow& row = cl.trace[static_cast<std::size_t>(spec.history_length() + k)];
      ASSERT_NEAR(sim.s(k, static_cast<Eigen::Index>(b)), row.s, 1e-9) << "step " << k;
      ASSERT_NEAR(sim.v(k, static_cast<Eigen::Index>(b)), row.v, 1e-9) << "step " << k;
      stopped += sim.v(k, static_cast<Eigen::Index>(b)) == 0.0 ? 1 : 0;
    }
  }
  EXPECT_GT(stopped, 20);  // the clamp was active for many steps
}

TEST(RolloutLoss, GradientMatchesCentralDifferences) {
  const Trajectory tr = test::ovrv_trajectory(300);
  const RolloutSet set = set_from(tr, tr.size());
  const std::vector<std::size_t> starts{10, 77, 150, 230};
  const int K = 25;
  for (const int layout : {0, 1, 2, 3, 4}) {  // as above: current row too, past only, changes, the heads
    const bool sees_current = layout != 1 && layout != 3 && layout != 4;
    NetSpec spec = layout == 3 ? physics_spec_for(3) : layout == 4 ? acc_physics_spec_for(3) : spec_for(sees_current, 3);
    if (layout == 2) {
      spec = test::increments_spec(2, 6, 3, 5, 4);
      spec.inc_std = {0.2, 0.05, 0.05, 0.06};
    }
    // Larger weights than the initialiser's, so the rollout drifts and the loss has a real slope.
    NetWeights w = weights_for(spec, 5);
    w.out_W *= 4.0;
    w.phy_W *= 3.0;
    NetWeights grad = zero_weights(spec);
    const RolloutTerms t = rollout_loss(spec, w, set, starts, K, Precision::kDouble, &grad);
    ASSERT_GT(t.spacing_mse, 1e-6);
    Eigen::VectorXd flat = flatten(w);
    const Eigen::VectorXd g = flatten(grad);
    std::mt19937_64 rng(3);
    std::uniform_int_distribution<Eigen::Index> pick(0, flat.size() - 1);
    int checked = 0;
    for (int trial = 0; trial < 40; ++trial) {
      const Eigen::Index i = pick(rng);
      const double h = 1e-6 * std::max(1.0, std::abs(flat(i)));
      NetWeights wp = w, wm = w;
      Eigen::VectorXd fp = flat, fm = flat;
      fp(i) += h;
      fm(i) -= h;
      unflatten(fp, wp);
      unflatten(fm, wm);
      const double lp = rollout_loss(spec, wp, set, starts, K, Precision::kDouble, nullptr).spacing_mse;
      const double lm = rollout_loss(spec, wm, set, starts, K, Precision::kDouble, nullptr).spacing_mse;
      const double fd = (lp - lm) / (2 * h);
      EXPECT_NEAR(g(i), fd, 1e-5 * std::max(1.0, std::abs(fd))) << "weight " << i << " layout " << layout;
      ++checked;
    }
    EXPECT_EQ(checked, 40);
  }
}

TEST(RolloutLoss, FloatAgreesWithDouble) {
  const Trajectory tr = test::ovrv_trajectory(300);
  const RolloutSet set = set_from(tr, tr.size());
  const NetSpec spec = spec_for(true);
  const NetWeights w = weights_for(spec, 9);
  const std::vector<std::size_t> starts{10, 100, 200};
  const double d = rollout_loss(spec, w, set, starts, 40, Precision::kDouble, nullptr).spacing_mse;
  const double f = rollout_loss(spec, w, set, starts, 40, Precision::kFloat, nullptr).spacing_mse;
  EXPECT_NEAR(f, d, 1e-3 * d + 1e-6);
}

TEST(RolloutLoss, StartsOutsideTheSetAreRefused) {
  const Trajectory tr = test::ovrv_trajectory(100);
  const RolloutSet set = set_from(tr, tr.size());
  const NetSpec spec = spec_for(true);
  const NetWeights w = weights_for(spec, 1);
  const std::vector<std::size_t> early{2}, late{90};  // h = 4 needs i0 >= 3; K = 20 needs i0 <= 79
  EXPECT_THROW(rollout_loss(spec, w, set, early, 20, Precision::kDouble, nullptr), std::invalid_argument);
  EXPECT_THROW(rollout_loss(spec, w, set, late, 20, Precision::kDouble, nullptr), std::invalid_argument);
  const std::vector<std::size_t> edge{3, 79};
  EXPECT_NO_THROW(rollout_loss(spec, w, set, edge, 20, Precision::kDouble, nullptr));
}

TEST(RolloutConfig, CurriculumDoublesUpToTheCapAndTheMemoryCapCutsTheBatch) {
  RolloutConfig c;
  c.steps = 50;
  c.steps_start = 10;
  c.grow_every = 4;
  EXPECT_EQ(c.steps_for_epoch(1), 10);
  EXPECT_EQ(c.steps_for_epoch(4), 10);
  EXPECT_EQ(c.steps_for_epoch(5), 20);
  EXPECT_EQ(c.steps_for_epoch(9), 40);
  EXPECT_EQ(c.steps_for_epoch(13), 50);
  EXPECT_EQ(c.steps_for_epoch(100), 50);
  c.starts = 16;
  c.max_window_evals = 400;
  EXPECT_EQ(c.starts_for(10), 16);
  EXPECT_EQ(c.starts_for(50), 8);
  EXPECT_EQ(c.starts_for(1000), 1);
  c.steps = 0;
  EXPECT_FALSE(c.enabled());
  EXPECT_EQ(c.steps_for_epoch(3), 0);
}

TEST(RolloutConfig, StartsAreDeterministicInRangeAndVary) {
  const Trajectory tr = test::ovrv_trajectory(200);
  const RolloutSet set = set_from(tr, tr.size());
  const auto a = draw_rollout_starts(set, 5, 30, 64, 7, 2, 3);
  EXPECT_EQ(a, draw_rollout_starts(set, 5, 30, 64, 7, 2, 3));
  EXPECT_NE(a, draw_rollout_starts(set, 5, 30, 64, 7, 2, 4));
  EXPECT_NE(a, draw_rollout_starts(set, 5, 30, 64, 8, 2, 3));
  for (const std::size_t i0 : a) {
    EXPECT_GE(i0, 4u);
    EXPECT_LE(i0, 169u);
  }
  EXPECT_TRUE(draw_rollout_starts(set, 5, 196, 8, 7, 1, 0).empty());  // 5 + 196 rows > 200
}

struct RolloutRun {
  Trajectory tr = test::ovrv_trajectory(900);
  NetSpec spec = spec_for(true);
  TrainingData d;
  RolloutSet set;
  TrainConfig c;
  RolloutRun() {
    spec.layers = 1;
    d = prepare_training_data(tr, 0.1, spec, nullptr);
    set = set_from(tr, chronological_split(tr.size()).train_end);
    c.max_epochs = 4;
    c.patience = 100;
    c.seed = 2;
    c.threads = 2;
    c.rollout.steps = 20;
    c.rollout.steps_start = 5;
    c.rollout.grow_every = 1;
    c.rollout.starts = 6;
  }
  TrainState train(const std::function<bool()>& stop = nullptr, TrainState* from = nullptr) const {
    Trainer t(spec, c, d.train.batch, d.val.batch);
    t.set_rollout_data(&set);
    TrainState s = from != nullptr ? *from : t.initial_state();
    t.run(s, stop, nullptr);
    return s;
  }
};

TEST(RolloutTraining, ReportsTheRolloutTermIsDeterministicAndResumesBitForBit) {
  const RolloutRun run;
  const TrainState a = run.train();
  ASSERT_EQ(a.history.size(), 4u);
  for (const auto& rec : a.history) {
    EXPECT_GT(rec.train.rollout, 0.0);
    // total = one-step MSE + weight x rollout MSE (no RDC terms for kMse)
    EXPECT_NEAR(rec.train.total, rec.train.mse + run.c.rollout.weight * rec.train.rollout, 1e-9 * rec.train.total);
  }
  const TrainState b = run.train();
  EXPECT_EQ(a.params, b.params);

  int polls = 0;
  TrainState stopped = run.train([&] { return ++polls >= 13; });
  ASSERT_FALSE(stopped.finished);
  const nlohmann::json id = {{"test", "rollout"}};
  TrainState resumed = checkpoint_from_json(nlohmann::json::parse(checkpoint_to_json(id, stopped).dump()), "ckpt",
                                            id, stopped.params.size());
  const TrainState c = run.train(nullptr, &resumed);
  EXPECT_EQ(c.params, a.params);
  EXPECT_EQ(c.history.back().train.rollout, a.history.back().train.rollout);
}

TEST(RolloutTraining, LowersTheRolloutErrorMoreThanOneStepTraining) {
  // On the OVRV fixture both learn; the one with the rollout term ends with a smaller K-step
  // closed-loop spacing error on the train rows (the quantity it minimises).
  RolloutRun with;
  with.c.max_epochs = 6;
  RolloutRun without = with;
  without.c.rollout.steps = 0;
  const TrainState a = with.train(), b = without.train();
  Trainer t(with.spec, with.c, with.d.train.batch, with.d.val.batch);
  const auto starts = draw_rollout_starts(with.set, with.spec.history_length(), 20, 200, 99, 1, 0);
  const double err_with = rollout_loss(with.spec, t.weights(a.params), with.set, starts, 20, Precision::kDouble, nullptr).spacing_mse;
  const double err_without = rollout_loss(with.spec, t.weights(b.params), with.set, starts, 20, Precision::kDouble, nullptr).spacing_mse;
  EXPECT_LT(err_with, err_without);
}

// ---------------------------------------------------------------------------------------------
// Streaming networks (racer-s): the carried state on the tape.

NetSpec streaming_spec(int seq_len = 4) {
  NetSpec spec = test::small_spec(2, 6, seq_len, 5, 4, false);
  spec.monotone = true;
  spec.streaming = true;
  return spec;
}

NetWeights streaming_weights(const NetSpec& spec, std::uint64_t seed) {
  NetWeights w = weights_for(spec, seed);
  sign_initial_weights(w);
  return w;
}

RolloutSet set_with_targets(const Trajectory& tr) {
  RolloutSet set = set_from(tr, tr.size());
  set.a = target_acceleration(tr, 1);
  return set;
}

TEST(StreamLoss, IsTheMseOfTheRuntimesTeacherForcedStream) {
  // The tape's teacher-forced stream predicts row i0 + j from the state that has read rows
  // i0 - L .. i0 + j - 1, exactly as the runtime's RecurrentVehicle stepping through the true rows.
  const Trajectory tr = test::ovrv_trajectory(500);
  RolloutSet set = set_with_targets(tr);
  const NetSpec spec = streaming_spec(5);
  const NetWeights w = streaming_weights(spec, 3);
  const NetModel model("racer-s", spec, w, NetPrecision::kDouble);
  const std::vector<std::size_t> starts{5, 120, 300};
  const int T = 150;
  set.a[130] = std::numeric_limits<double>::quiet_NaN();  // an undefined target is not scored
  const StreamTerms terms = stream_loss(spec, w, set, starts, T, Precision::kDouble, nullptr);
  double sum = 0;
  std::size_t rows = 0;
  std::vector<CfState> states(tr.size());
  for (std::size_t i = 0; i < tr.size(); ++i) states[i] = {tr.s[i], tr.v[i], tr.vl[i]};
  const auto h = static_cast<std::size_t>(spec.history_length());
  for (const std::size_t i0 : starts) {
    RecurrentVehicle vehicle(model);
    for (int j = 0; j < T; ++j) {
      const std::size_t t = i0 + static_cast<std::size_t>(j);
      const double a = vehicle.step(std::span<const CfState>(states.data() + t + 1 - h, h));
      if (!std::isfinite(set.a[t])) continue;
      sum += (a - set.a[t]) * (a - set.a[t]);
      ++rows;
    }
  }
  EXPECT_EQ(terms.rows, rows);
  EXPECT_EQ(terms.rows, starts.size() * T - 2);  // row 130 lies in two streams
  EXPECT_NEAR(terms.mse, sum / static_cast<double>(rows), 1e-12 * terms.mse);
  // float agrees closely
  const double f = stream_loss(spec, w, set, starts, T, Precision::kFloat, nullptr).mse;
  EXPECT_NEAR(f, terms.mse, 1e-3 * terms.mse);
}

TEST(StreamLoss, GradientsMatchCentralDifferences) {
  const Trajectory tr = test::ovrv_trajectory(300);
  const RolloutSet set = set_with_targets(tr);
  const NetSpec spec = streaming_spec(3);
  NetWeights w = streaming_weights(spec, 5);
  w.out_W *= 4.0;
  w.phy_W *= 3.0;
  const std::vector<std::size_t> starts{10, 77, 150, 200};
  // Both streaming terms: the teacher-forced stream MSE and the closed-loop rollout's spacing MSE.
  for (const bool closed_loop_term : {false, true}) {
    auto loss = [&](const NetWeights& x, NetWeights* grad) {
      return closed_loop_term ? rollout_loss(spec, x, set, starts, 40, Precision::kDouble, grad).spacing_mse
                              : stream_loss(spec, x, set, starts, 60, Precision::kDouble, grad).mse;
    };
    NetWeights grad = zero_weights(spec);
    ASSERT_GT(loss(w, &grad), 1e-8);
    const Eigen::VectorXd flat = flatten(w), g = flatten(grad);
    std::mt19937_64 rng(3);
    std::uniform_int_distribution<Eigen::Index> pick(0, flat.size() - 1);
    for (int trial = 0; trial < 40; ++trial) {
      const Eigen::Index i = pick(rng);
      const double h = 1e-6 * std::max(1.0, std::abs(flat(i)));
      NetWeights wp = w, wm = w;
      Eigen::VectorXd fp = flat, fm = flat;
      fp(i) += h;
      fm(i) -= h;
      unflatten(fp, wp);
      unflatten(fm, wm);
      const double fd = (loss(wp, nullptr) - loss(wm, nullptr)) / (2 * h);
      EXPECT_NEAR(g(i), fd, 1e-5 * std::max(1.0, std::abs(fd))) << "weight " << i << " closed loop " << closed_loop_term;
    }
  }
}

TEST(StreamLoss, RefusesStartsWithoutRoomAndWindowNets) {
  const Trajectory tr = test::ovrv_trajectory(100);
  const RolloutSet set = set_with_targets(tr);
  const NetSpec spec = streaming_spec(4);
  const NetWeights w = streaming_weights(spec, 1);
  const std::vector<std::size_t> early{3}, late{61}, edge{4, 60};  // L = 4 warm-up rows, 40 rows
  EXPECT_THROW(stream_loss(spec, w, set, early, 40, Precision::kDouble, nullptr), std::invalid_argument);
  EXPECT_THROW(stream_loss(spec, w, set, late, 40, Precision::kDouble, nullptr), std::invalid_argument);
  EXPECT_NO_THROW(stream_loss(spec, w, set, edge, 40, Precision::kDouble, nullptr));
  NetSpec window = spec;
  window.streaming = false;
  EXPECT_THROW(stream_loss(window, w, set, edge, 40, Precision::kDouble, nullptr), std::invalid_argument);
}

TEST(StreamLoss, AStreamNeverRunsFromOneFileIntoTheNext) {
  // Two runs as two stretches: targets that read past a stretch's end are undefined, a stream (its
  // warm-up rows included) must lie inside one stretch, drawn starts always do, and a stream scores
  // the same numbers whatever follows its stretch.
  const Trajectory tr = test::ovrv_trajectory(300);
  const int k = 2;
  const std::vector<double> a = target_acceleration(tr, k);
  RolloutSet two;
  two.dt = tr.dt;
  two.append(tr.s, tr.v, tr.vl, 0, 150, &a, k);
  two.append(tr.s, tr.v, tr.vl, 150, 300, &a, k);
  ASSERT_EQ(two.a.size(), two.size());
  for (const std::size_t i : {148u, 149u, 298u, 299u}) EXPECT_TRUE(std::isnan(two.a[i])) << i;
  EXPECT_EQ(two.a[147], a[147]);
  EXPECT_EQ(two.a[150], a[150]);
  EXPECT_THROW(two.append(tr.s, tr.v, tr.vl, 0, 10), std::invalid_argument);  // targets for all, or none

  const NetSpec spec = streaming_spec(4);
  const NetWeights w = streaming_weights(spec, 7);
  const int T = 20;
  auto loss = [&](const RolloutSet& set, std::size_t i0) {
    return stream_loss(spec, w, set, std::span(&i0, 1), T, Precision::kDouble, nullptr);
  };
  EXPECT_NO_THROW(loss(two, 130));                                 // rows 126 .. 149: the first run
  EXPECT_THROW(loss(two, 131), std::invalid_argument);             // its last row would be the next run's
  EXPECT_THROW(loss(two, 153), std::invalid_argument);             // its warm-up would read the first run
  EXPECT_NO_THROW(loss(two, 154));
  RolloutSet first;
  first.dt = tr.dt;
  first.append(tr.s, tr.v, tr.vl, 0, 150, &a, k);
  const StreamTerms alone = loss(first, 130), joined = loss(two, 130);
  EXPECT_EQ(alone.mse, joined.mse);
  EXPECT_EQ(alone.rows, static_cast<std::size_t>(T - k));  // the last k rows read the next run: unscored
  for (const std::size_t i0 : draw_rollout_starts(two, spec.history_length(), T - 1, 500, 3, 1, 0, kStreamSalt)) {
    ASSERT_TRUE(two.valid_start(i0, spec.history_length(), T - 1)) << i0;
    ASSERT_TRUE(i0 + T <= 150 || i0 >= 154) << i0;
  }
}

TEST(StreamTraining, ValidatesOnOneStreamPerFilePooledOverTheirRows) {
  const Trajectory tr = test::ovrv_trajectory(900);
  NetSpec spec = streaming_spec();
  spec.layers = 1;
  const TrainingData d = prepare_training_data(tr, 0.1, spec, nullptr);
  const std::vector<double> a = target_acceleration(tr, 1);
  RolloutSet train, val;
  train.dt = val.dt = tr.dt;
  train.append(tr.s, tr.v, tr.vl, 0, 700, &a, 1);
  val.append(tr.s, tr.v, tr.vl, 700, 800, &a, 1);  // two "files'" validation spans
  val.append(tr.s, tr.v, tr.vl, 800, 870, &a, 1);
  TrainConfig c;
  c.max_epochs = 1;
  c.stream.steps = 40;
  c.stream.starts = 2;
  Trainer t(spec, c, d.train.batch, d.val.batch);
  t.set_rollout_data(&train);
  t.set_validation_rows(&val);
  TrainState s = t.initial_state();
  t.run(s, nullptr, nullptr);
  const NetWeights w = t.weights(s.params);
  const std::size_t L = static_cast<std::size_t>(spec.seq_len), s1 = L, s2 = 100 + L;
  const StreamTerms one = stream_loss(spec, w, val, std::span(&s1, 1), static_cast<int>(100 - L), c.loss.precision, nullptr);
  const StreamTerms two = stream_loss(spec, w, val, std::span(&s2, 1), static_cast<int>(70 - L), c.loss.precision, nullptr);
  EXPECT_EQ(one.rows, 100 - L - 1);  // each span's last row has no target (k = 1)
  EXPECT_EQ(two.rows, 70 - L - 1);
  EXPECT_NEAR(s.history.back().val.mse,
              (one.mse * static_cast<double>(one.rows) + two.mse * static_cast<double>(two.rows)) /
                  static_cast<double>(one.rows + two.rows),
              1e-12);
}

struct StreamRun {
  Trajectory tr = test::ovrv_trajectory(900);
  NetSpec spec = streaming_spec();
  TrainingData d;
  RolloutSet train, val;
  TrainConfig c;
  StreamRun() {
    spec.layers = 1;
    d = prepare_training_data(tr, 0.1, spec, nullptr);
    const SplitRows rows = chronological_split(tr.size());
    train = set_with_targets(tr);
    val = train;
    auto cut = [](RolloutSet& s, std::size_t lo, std::size_t hi) {
      for (auto* v : {&s.s, &s.v, &s.vl, &s.a}) *v = std::vector<double>(v->begin() + static_cast<std::ptrdiff_t>(lo), v->begin() + static_cast<std::ptrdiff_t>(hi));
      s.a.back() = std::numeric_limits<double>::quiet_NaN();
    };
    cut(train, 0, rows.train_end);
    cut(val, rows.train_end, rows.val_end);
    c.max_epochs = 4;
    c.patience = 100;
    c.seed = 2;
    c.threads = 2;
    c.stream.steps = 60;
    c.stream.starts = 4;
    c.loss.kind = LossKind::kRacer;
    c.loss.derivative = RdcDerivative::kWindow;
    c.loss.mse_weight = 0.0;
  }
  TrainState run(const std::function<bool()>& stop = nullptr, TrainState* from = nullptr) const {
    Trainer t(spec, c, d.train.batch, d.val.batch);
    t.set_rollout_data(&train);
    t.set_validation_rows(&val);
    TrainState s = from != nullptr ? *from : t.initial_state();
    t.run(s, stop, nullptr);
    return s;
  }
};

TEST(StreamTraining, LearnsOnStreamsValidatesOnOneAndResumesBitForBit) {
  const StreamRun r;
  const TrainState a = r.run();
  ASSERT_EQ(a.history.size(), 4u);
  EXPECT_LT(a.history.back().train.mse, a.history.front().train.mse);
  EXPECT_LT(a.history.back().val.mse, a.history.front().val.mse);
  // The validation loss is one teacher-forced stream through the validation rows.
  Trainer t(r.spec, r.c, r.d.train.batch, r.d.val.batch);
  t.set_rollout_data(&r.train);
  t.set_validation_rows(&r.val);
  const NetWeights w = t.weights(a.params);
  const std::size_t start = static_cast<std::size_t>(r.spec.seq_len);
  EXPECT_NEAR(a.history.back().val.mse,
              stream_loss(r.spec, w, r.val, std::span(&start, 1), static_cast<int>(r.val.size() - start),
                          r.c.loss.precision, nullptr).mse,
              1e-12);
  // The windows carry racer-m's penalties (reported), the MSE is the streams'.
  for (const auto& rec : a.history) EXPECT_NEAR(rec.train.total, rec.train.mse + rec.train.rdc_v + rec.train.rdc_s + rec.train.rdc_r, 1e-9);
  EXPECT_EQ(r.run().params, a.params);
  int polls = 0;
  TrainState stopped = r.run([&] { return ++polls >= 9; });
  ASSERT_FALSE(stopped.finished);
  const nlohmann::json id = {{"test", "stream"}};
  TrainState resumed = checkpoint_from_json(nlohmann::json::parse(checkpoint_to_json(id, stopped).dump()), "ckpt", id,
                                            stopped.params.size());
  EXPECT_EQ(r.run(nullptr, &resumed).params, a.params);
}

}  // namespace
}  // namespace racer
