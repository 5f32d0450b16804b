#pragma once
// The training loop shared by NN, PINN and RACER (only the LossConfig differs), with the
// reference's protocol: shuffled mini-batches (last partial batch kept), Adam, and early stopping
// on the model's own loss on the validation windows (patience epochs without improvement), the
// best epoch's weights restored at the end.
//
// Everything a run depends on lives in TrainState, which a checkpoint stores whole: weights, Adam
// moments, the RNG state at the start of the current epoch (its batch order is redrawn from it),
// how many batches of that epoch are done and the partial sums, best-so-far and history. Resuming
// from a state saved between any two batches therefore continues bit for bit as if never stopped.
//
// Threads: each mini-batch is split into `threads` contiguous parts whose gradients are computed
// concurrently and summed in part order, weighted by part size. A given (seed, threads) always gives
// identical weights; different thread counts differ in the last bits (the sums associate differently).
#include <cstddef>
#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "models/net_spec.h"
#include "train/adam.h"
#include "train/net_loss.h"
#include "common/rng.h"
#include "train/rollout_loss.h"
#include "common/worker_pool.h"

namespace racer {

struct TrainConfig {
  LossConfig loss;
  int max_epochs = 200;
  int patience = 10;
  int batch = 64;
  AdamConfig adam;
  std::uint64_t seed = 0;
  int threads = 2;
  // Model selection. Unset: the best epoch is the one with the lowest validation loss (the
  // reference's protocol). Set: the lowest select_score(weights) after each epoch instead, e.g. the
  // closed-loop spacing RMSE on the validation rows (train_run.h), since a model is used as a
  // controller and a low one-step loss does not make a stable one. Early stopping then counts epochs
  // without a better score. NaN counts as +inf.
  std::function<double(const NetWeights&)> select_score;
  // The untrained weights are a candidate too ("epoch 0"): scored (select_score, or the validation
  // loss) before the first step, and kept if no epoch beats them. For a network whose initial
  // output means something (racer-phys starts as exactly its calibrated physics), so training that
  // does not help on the validation runs cannot replace it by something worse.
  bool select_initial = false;
  // Rollout training (train/rollout_loss.h): adds weight x the closed-loop spacing MSE of K-step
  // rollouts from random train rows to every step's loss. Needs set_rollout_data(). The train
  // totals include that term; the validation loss does not (it stays the one-step loss), which is
  // one more reason to select in closed loop (select_score) when training with rollouts.
  RolloutConfig rollout;
  // How a streaming network (spec.streaming; window networks ignore this) learns its data loss
  // (train/rollout_loss.h StreamConfig): when enabled, each step's data loss is the teacher-forced
  // stream MSE from stream.starts random train rows instead of the window batch's (an epoch still
  // takes as many steps as there are window batches), and the validation loss is one stream
  // through each stretch of the validation rows (one per file). With loss.kind kRacer the window batch still carries the RDC
  // penalties (loss.mse_weight should then be 0: the MSE is the streams'). Needs
  // set_rollout_data() and set_validation_rows(). steps = 0 trains a streaming network on windows,
  // i.e. as racer-m.
  StreamConfig stream;
};

// Batch-size weighted means of the loss terms.
struct EpochRecord {
  int epoch = 0;        // 1-based; 0 is the untrained model (TrainConfig.select_initial)
  LossTerms train;      // over the epoch's mini-batches (weights changing as it goes, as the reference)
  LossTerms val;        // on the validation windows with the weights at the end of the epoch
  double seconds = 0;   // wall time of the train pass plus the validation loss
  double score = std::numeric_limits<double>::quiet_NaN();  // select_score, when one is set
};

struct TrainState {
  int epochs_done = 0;
  // Within the current epoch (epochs_done + 1): batches already applied, and the sums so far.
  std::size_t batches_done = 0;
  LossTerms partial_sum;      // sum over the applied batches of terms * batch size
  double partial_seconds = 0;
  SeededRng::State epoch_rng{};  // the RNG state from which the current epoch's order is drawn
  Eigen::VectorXd params;     // flat weights (train/weight_vector.h order)
  AdamState adam;
  Eigen::VectorXd best_params;
  double best_val = std::numeric_limits<double>::infinity();
  int best_epoch = 0;
  int wait = 0;               // epochs since the best
  bool finished = false;
  std::vector<EpochRecord> history;
  // With select_initial: the untrained weights' validation loss and score (epoch 0), once scored.
  std::optional<EpochRecord> initial;
};

enum class StopReason { kEarlyStopping, kMaxEpochs, kInterrupted };
const char* to_string(StopReason reason);

class Trainer {
 public:
  // train and val must outlive the trainer. Throws std::invalid_argument on bad settings.
  Trainer(NetSpec spec, TrainConfig config, const NetBatch& train, const NetBatch& val);

  // The state before epoch 1: weights from init_weights() with SeededRng(seed), which then goes on to
  // draw the batch orders.
  TrainState initial_state() const;

  using EpochCallback = std::function<void(const EpochRecord&, const TrainState&)>;
  // Trains from `state` until early stopping, max_epochs, or should_stop() returning true (checked
  // after every batch; then `state` is consistent for a checkpoint and kInterrupted is returned).
  // With config.select_initial, a fresh state's weights are scored first as epoch 0 (best_epoch 0
  // when no epoch beats them).
  StopReason run(TrainState& state, const std::function<bool()>& should_stop, const EpochCallback& on_epoch);

  // The rows rollouts start from (the train split); must outlive the trainer. Without it, or with
  // config.rollout.steps == 0, training is one-step only.
  void set_rollout_data(const RolloutSet* set) { rollout_set_ = set; }
  // The validation rows, one stretch per file (streaming training validates on one stream through
  // each, their MSE pooled over the rows); must outlive the trainer.
  void set_validation_rows(const RolloutSet* set) { validation_rows_ = set; }

  // The loss on `batch` (no gradient), split over the threads; chunked to bound memory.
  LossTerms evaluate(const NetWeights& weights, const NetBatch& batch);
  // What early stopping and val-loss selection watch: evaluate() on the validation windows, or with
  // streaming training the MSE of one teacher-forced stream through the validation rows.
  LossTerms validation_loss(const NetWeights& weights);

  // Frees every worker thread's autodiff tapes (the memory of training); run() works after it too.
  void release_memory();

  // The best weights of a state (after run(), the ones to save).
  NetWeights best_weights(const TrainState& state) const;
  NetWeights weights(const Eigen::VectorXd& flat) const;

  const NetSpec& spec() const { return spec_; }
  const TrainConfig& config() const { return config_; }

 private:
  // One optimiser step on train rows order[begin, end); returns the batch's loss terms.
  LossTerms train_step(TrainState& state, const std::vector<std::size_t>& order, std::size_t begin,
                       std::size_t end, Adam& adam);

  NetSpec spec_;
  TrainConfig config_;
  const NetBatch& train_;
  const NetBatch& val_;
  std::unique_ptr<WorkerPool> pool_;
  NetWeights shape_;  // zero weights of the spec's shapes, copied to get shaped buffers
  // Reused by every train_step (no allocation per step): the step's weights, and per thread part
  // its rows and its gradient; the summed flat gradient.
  NetWeights step_weights_;
  std::vector<NetWeights> part_grads_;
  std::vector<NetBatch> part_batches_;
  Eigen::VectorXd step_grad_;
  // Adds the rollout term of this step (its starts drawn from the seed, epoch and batch index).
  void add_rollout_step(const TrainState& state, LossTerms& batch_terms, Eigen::VectorXd& grad);
  // The step's data term from teacher-forced streams (config_.stream), into batch_terms and grad.
  void add_stream_step(const TrainState& state, LossTerms& batch_terms, Eigen::VectorXd& grad);
  bool streams_ = false;  // config_.stream applies: a streaming network with streams enabled
  const RolloutSet* rollout_set_ = nullptr;
  const RolloutSet* validation_rows_ = nullptr;
  std::vector<NetWeights> rollout_grads_;
  // spec.monotone: (flat index, +1 for >= 0 / -1 for <= 0) of every sign-constrained weight.
  std::vector<std::pair<Eigen::Index, int>> sign_constraints_;
};

// The mini-batches of one epoch as [begin, end) ranges into its shuffled order: consecutive, of
// `batch` rows each, the last partial batch kept (as the reference does).
std::vector<std::pair<std::size_t, std::size_t>> batch_bounds(std::size_t n, std::size_t batch);

// Loss terms arithmetic for the weighted means.
LossTerms scaled(const LossTerms& t, double factor);
LossTerms plus(const LossTerms& a, const LossTerms& b);

}  // namespace racer
