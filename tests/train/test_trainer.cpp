// The training loop: it learns, it is deterministic, early stopping restores the best epoch,
// resuming continues bit for bit, and the RACER penalty removes RDC violations.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <iostream>

#include "common/error.h"
#include "net/net_eval.h"
#include "train/checkpoint.h"
#include "train/rdc_analysis.h"
#include "train/trainer.h"
#include "train/weight_vector.h"
#include "train/windows.h"
#include "train_fixtures.h"

namespace racer {
namespace {

NetSpec tiny_spec() {
  NetSpec s;
  s.layers = 1;
  s.hidden = 8;
  s.seq_len = 5;
  s.dense = 8;
  s.merge = 8;
  return s;
}

struct Data {
  Trajectory tr;
  NetSpec spec = tiny_spec();
  TrainingData d;
  explicit Data(std::size_t n = 1500, double noise = 0.0, OvrvParams p = {0.2, 0.4, 4.0, 1.2}) {
    tr = test::ovrv_trajectory(n, 1, p, noise);
    d = prepare_training_data(tr, 0.1, spec, nullptr);
  }
};

TrainConfig config(LossKind kind, int epochs, std::uint64_t seed = 0, int threads = 1) {
  TrainConfig c;
  c.loss.kind = kind;
  c.max_epochs = epochs;
  c.patience = 1000;
  c.seed = seed;
  c.threads = threads;
  return c;
}

TrainState train(const Data& data, const TrainConfig& c) {
  Trainer t(data.spec, c, data.d.train.batch, data.d.val.batch);
  TrainState s = t.initial_state();
  t.run(s, nullptr, nullptr);
  return s;
}

TEST(Trainer, ShortTrainingLowersTheValidationMse) {
  const Data data;
  Trainer t(data.spec, config(LossKind::kMse, 8), data.d.train.batch, data.d.val.batch);
  TrainState s = t.initial_state();
  const double before = t.evaluate(t.weights(s.params), data.d.val.batch).mse;
  int epochs_seen = 0;
  EXPECT_EQ(t.run(s, nullptr, [&](const EpochRecord& r, const TrainState&) { epochs_seen = r.epoch; }),
            StopReason::kMaxEpochs);
  EXPECT_EQ(epochs_seen, 8);
  ASSERT_EQ(s.history.size(), 8u);
  const double after = t.evaluate(t.best_weights(s), data.d.val.batch).mse;
  EXPECT_LT(after, 0.1 * before) << "before " << before << " after " << after;
  // The history's numbers are the evaluation's numbers.
  EXPECT_EQ(s.history[static_cast<std::size_t>(s.best_epoch - 1)].val.mse, after);
  EXPECT_LT(s.history.back().train.total, s.history.front().train.total);
}

TEST(Trainer, SameSeedSameWeightsOtherSeedOtherWeights) {
  const Data data(800);
  const TrainState a = train(data, config(LossKind::kMse, 2, 0, 1));
  const TrainState b = train(data, config(LossKind::kMse, 2, 0, 1));
  const TrainState c = train(data, config(LossKind::kMse, 2, 1, 1));
  EXPECT_EQ(a.params, b.params);
  EXPECT_NE(a.params, c.params);
  // Two threads: deterministic too, and the same training up to rounding in the gradient sums.
  const TrainState d = train(data, config(LossKind::kMse, 2, 0, 2));
  const TrainState e = train(data, config(LossKind::kMse, 2, 0, 2));
  EXPECT_EQ(d.params, e.params);
  EXPECT_LT((d.params - a.params).norm(), 1e-6 * a.params.norm());
}

// `train` runs in float by default: as deterministic as double for a given seed and thread count,
// and the same training as double up to float rounding.
TEST(Trainer, FloatTrainingIsDeterministicAndTracksDouble) {
  const Data data(800);
  for (int threads : {1, 2}) {
    TrainConfig c = config(LossKind::kRacer, 2, 0, threads);
    const TrainState dbl = train(data, c);
    c.loss.precision = Precision::kFloat;
    const TrainState a = train(data, c);
    const TrainState b = train(data, c);
    EXPECT_EQ(a.params, b.params) << threads << " threads";
    EXPECT_NE(a.params, dbl.params) << "float arithmetic was not used";
    EXPECT_LT((a.params - dbl.params).norm(), 1e-3 * dbl.params.norm()) << threads << " threads";
    EXPECT_NEAR(a.history.back().val.total, dbl.history.back().val.total, 1e-3 * dbl.history.back().val.total);
  }
}

TEST(Trainer, EarlyStoppingRestoresTheBestEpochsWeights) {
  const Data data(800);
  // A validation set whose targets are the negated truth: the better the net fits the train
  // windows, the worse it does here, so the validation loss soon stops improving.
  NetBatch val = data.d.val.batch;
  val.target = -val.target.array() + 0.3;
  TrainConfig c = config(LossKind::kMse, 100);
  c.patience = 3;
  Trainer t(data.spec, c, data.d.train.batch, val);
  TrainState s = t.initial_state();
  EXPECT_EQ(t.run(s, nullptr, nullptr), StopReason::kEarlyStopping);
  ASSERT_LT(s.epochs_done, 100);
  EXPECT_EQ(s.epochs_done, s.best_epoch + 3);
  double best = 1e300;
  int arg = 0;
  for (const auto& r : s.history) {
    if (r.val.total < best) best = r.val.total, arg = r.epoch;
  }
  EXPECT_EQ(s.best_epoch, arg);
  // The restored weights are that epoch's: they reproduce its validation loss exactly, and they
  // are not the last epoch's.
  EXPECT_EQ(t.evaluate(t.best_weights(s), val).total, best);
  EXPECT_NE(s.best_params, s.params);
}

void expect_same_history(const TrainState& a, const TrainState& b) {
  ASSERT_EQ(a.history.size(), b.history.size());
  for (std::size_t i = 0; i < a.history.size(); ++i) {
    EXPECT_EQ(a.history[i].train.total, b.history[i].train.total) << "epoch " << i + 1;
    EXPECT_EQ(a.history[i].val.total, b.history[i].val.total) << "epoch " << i + 1;
    EXPECT_EQ(a.history[i].val.rdc_v, b.history[i].val.rdc_v) << "epoch " << i + 1;
  }
}

// Straight through 6 epochs vs stopped after `stop_after_batches` batches, checkpointed through its
// JSON text, and resumed in a fresh trainer.
void check_resume(LossKind kind, int threads, int stop_after_batches) {
  const Data data(800);
  TrainConfig c = config(kind, 6, 3, threads);
  const TrainState straight = train(data, c);

  Trainer first(data.spec, c, data.d.train.batch, data.d.val.batch);
  TrainState s = first.initial_state();
  int batches = 0;
  const auto stop = [&] { return ++batches >= stop_after_batches; };
  ASSERT_EQ(first.run(s, stop, nullptr), StopReason::kInterrupted);
  const nlohmann::json run = {{"test", "resume"}, {"max_epochs", 6}};
  const std::string text = checkpoint_to_json(run, s).dump();
  TrainState resumed = checkpoint_from_json(nlohmann::json::parse(text), "ckpt", run, s.params.size());
  EXPECT_EQ(resumed.epochs_done, s.epochs_done);
  EXPECT_EQ(resumed.batches_done, s.batches_done);

  Trainer second(data.spec, c, data.d.train.batch, data.d.val.batch);
  EXPECT_EQ(second.run(resumed, nullptr, nullptr), StopReason::kMaxEpochs);
  EXPECT_EQ(resumed.epochs_done, 6);
  EXPECT_EQ(resumed.params, straight.params);
  EXPECT_EQ(resumed.best_params, straight.best_params);
  EXPECT_EQ(resumed.adam.m, straight.adam.m);
  EXPECT_EQ(resumed.best_epoch, straight.best_epoch);
  expect_same_history(resumed, straight);
}

// should_stop is polled after every batch (the last batch of an epoch: after its validation), so
// the n-th poll follows the n-th batch.
std::size_t batches_per_epoch() {
  const Data data(800);
  return batch_bounds(static_cast<std::size_t>(data.d.train.batch.target.size()), 64).size();
}

TEST(Trainer, ResumeAtAnEpochBoundaryIsBitForBit) {
  // Train 3 epochs, stop, resume for the other 3.
  check_resume(LossKind::kMse, 1, static_cast<int>(3 * batches_per_epoch()));
}

TEST(Trainer, ResumeMidEpochIsBitForBit) {
  check_resume(LossKind::kMse, 1, static_cast<int>(2 * batches_per_epoch() + 3));
}

TEST(Trainer, ResumeRacerWithTwoThreadsIsBitForBit) {
  check_resume(LossKind::kRacer, 2, static_cast<int>(batches_per_epoch() + 5));
}

TEST(Trainer, CheckpointOfAnotherRunIsRefused) {
  const Data data(800);
  Trainer t(data.spec, config(LossKind::kMse, 1), data.d.train.batch, data.d.val.batch);
  const TrainState s = t.initial_state();
  const nlohmann::json doc = checkpoint_to_json({{"seed", 0}, {"max_epochs", 5}}, s);
  // A higher epoch limit is fine; another seed is not.
  EXPECT_NO_THROW(checkpoint_from_json(doc, "ckpt", {{"seed", 0}, {"max_epochs", 50}}, s.params.size()));
  EXPECT_THROW(checkpoint_from_json(doc, "ckpt", {{"seed", 1}, {"max_epochs", 5}}, s.params.size()), InputError);
  EXPECT_THROW(checkpoint_from_json(doc, "ckpt", {{"seed", 0}}, s.params.size() + 1), InputError);
  nlohmann::json broken = doc;
  broken["state"]["epoch_rng"][2] = "xyz";
  EXPECT_THROW(checkpoint_from_json(broken, "ckpt", {{"seed", 0}}, s.params.size()), InputError);
  broken = doc;
  broken["state"].erase("adam");
  EXPECT_THROW(checkpoint_from_json(broken, "ckpt", {{"seed", 0}}, s.params.size()), InputError);
}

TEST(Trainer, RacerDrivesRdcViolationsAtTrainPointsToZero) {
  // The truth's da/dr = k2 is small next to the noise, so an unconstrained net gets the sign of
  // da/dr (and others) wrong at many points; RACER's penalties push every derivative to the
  // rational side at almost no cost in MSE, because the truth is rational.
  const Data data(1500, 0.3, OvrvParams{0.05, 0.02, 4.0, 1.2});
  const TrainState nn = train(data, config(LossKind::kMse, 25));
  TrainConfig rc = config(LossKind::kRacer, 25);
  rc.loss.lambda = {1, 1, 1};
  const TrainState racer = train(data, rc);
  Trainer t(data.spec, rc, data.d.train.batch, data.d.val.batch);
  const RdcRates nn_rates =
      rdc_rates(net_input_derivatives(data.spec, t.best_weights(nn), data.d.train.batch, InputDerivative::kPhy));
  const RdcRates racer_rates =
      rdc_rates(net_input_derivatives(data.spec, t.best_weights(racer), data.d.train.batch, InputDerivative::kPhy));
  const double nn_worst = std::max({nn_rates.dv_pct, nn_rates.ds_pct, nn_rates.dr_pct});
  EXPECT_GT(nn_worst, 20.0) << "the unconstrained net should violate somewhere for this test to mean anything";
  EXPECT_LT(racer_rates.dv_pct, 1.0);
  EXPECT_LT(racer_rates.ds_pct, 1.0);
  EXPECT_LT(racer_rates.dr_pct, 1.0);
  std::cout << "NN violations % v/s/r: " << nn_rates.dv_pct << " " << nn_rates.ds_pct << " " << nn_rates.dr_pct
            << "; RACER: " << racer_rates.dv_pct << " " << racer_rates.ds_pct << " " << racer_rates.dr_pct
            << " best epochs " << nn.best_epoch << " " << racer.best_epoch << "\n";
}

}  // namespace
}  // namespace racer
