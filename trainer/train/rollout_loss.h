#pragma once
// Rollout training (back-propagation through the simulation): the model drives the follower in
// closed loop for K steps from true states of the train split, reading its OWN simulated history,
// and the loss is the spacing error of that rollout. The gradient flows through the integrator and
// every model call back to the weights, so training sees, and corrects, the drift that one-step
// (teacher-forced) training never experiences.
//
// The rollout is the evaluator's protocol (eval/rollout.h) on the tape, batched over start rows:
//   rows [i0-h+1, i0] are true (h = history_length()); then for k = 0..K-1
//   a_k = net(window ending at row i0+k),  v' = max(0, v + a dt),  s' = s + (vl - v) dt  (paper Euler),
// with the true leader speed. eval/integrator.h's integrate_step cannot run on batched tape values
// (it branches per value), so the step is spelled out here once; tests/train/test_rollout_loss.cpp
// checks that it reproduces closed_loop() (which uses integrate_step) to rounding.
#include <cstddef>
#include <cstdint>
#include <span>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "models/net_spec.h"
#include "train/net_loss.h"

namespace racer {

// The rows rollouts may use: contiguous stretches of trajectories (the train span of every file),
// one after the other. A rollout stays inside one stretch: its window and its K steps never run
// from the end of one file into the next.
struct RolloutSet {
  std::vector<double> s, v, vl;  // per row, physical units, the stretches concatenated
  // The target acceleration per row (NaN where undefined), or empty: what teacher-forced streams
  // are scored on (stream_loss); closed-loop rollouts do not read it.
  std::vector<double> a;
  double dt = 0.1;
  // Where each stretch ends (exclusive offsets, increasing, the last = size()); empty = one stretch.
  std::vector<std::size_t> stretch_ends;
  std::size_t size() const { return s.size(); }
  // Appends rows [lo, hi) of one trajectory as a new stretch, with their targets a_rows[lo, hi)
  // (its target interval k rows: a target that reads a row past hi is undefined inside the stretch,
  // NaN, as in window_ends) if a_rows is given. Every stretch of a set has targets, or none does.
  void append(const std::vector<double>& s_rows, const std::vector<double>& v_rows, const std::vector<double>& vl_rows,
              std::size_t lo, std::size_t hi, const std::vector<double>* a_rows = nullptr, int k = 1);
  // The stretches as [begin, end) offsets.
  std::vector<std::pair<std::size_t, std::size_t>> stretches() const;
  // Valid start rows for K steps with a window of h states: [begin + h - 1, end - 1 - K] in each
  // stretch. Whether any stretch has one; whether i0 is one.
  bool fits(int h, int K) const;
  bool valid_start(std::size_t i0, int h, int K) const;
};

// How rollout training is mixed into the one-step loss (train/trainer.h).
struct RolloutConfig {
  // K at the end of the curriculum; 0 = no rollout loss; kAuto = the model's default, which a
  // training run resolves (train_run.h resolve_rollout) before anything reads it.
  static constexpr int kAuto = -1;
  int steps = kAuto;
  // Defaults: the recipe measured on the OpenACC files (docs/results.md), used with steps = 80.
  int steps_start = 10;    // K in the first epoch
  int grow_every = 3;      // K doubles every this many epochs, up to `steps`
  int starts = 8;          // rollouts per optimiser step (fewer when the memory cap needs it)
  double weight = 1.0;     // total loss = one-step loss + weight * rollout spacing MSE (m^2)
  // Memory cap: starts x K model evaluations per step at most (each keeps its graph for the
  // reverse pass; `train` prints its peak memory).
  int max_window_evals = 2048;

  bool enabled() const { return steps > 0; }
  // K for a 1-based epoch: steps_start, doubled every grow_every epochs, capped at steps.
  int steps_for_epoch(int epoch) const;
  // Rollouts per step at K steps: starts, reduced to respect max_window_evals (at least 1).
  int starts_for(int K) const;
};

struct RolloutTerms {
  double spacing_mse = 0;  // mean over starts and steps of (s_sim - s_true)^2, m^2
};

// The rollout loss (spacing MSE) from each start row; with grad, also d spacing_mse / d weights.
// Throws std::invalid_argument if a start does not leave room for the window and K steps.
RolloutTerms rollout_loss(const NetSpec& spec, const NetWeights& w, const RolloutSet& set,
                          std::span<const std::size_t> starts, int K, Precision precision, NetWeights* grad);

// The simulated spacing and speed (K x starts each, row k = state after step k+1) in double; for
// tests and diagnostics.
struct RolloutTrajectory {
  Eigen::MatrixXd s, v;
};
RolloutTrajectory rollout_trajectory(const NetSpec& spec, const NetWeights& w, const RolloutSet& set,
                                     std::span<const std::size_t> starts, int K);

// Frees the calling thread's rollout tapes (the trainer's release_memory()).
void release_rollout_tapes();

// `count` start rows drawn uniformly from the valid starts for K steps (of all stretches), from a
// generator seeded by (seed, epoch, batch) alone: a resumed run redraws exactly the starts it would
// have drawn. `salt` keeps the draws of different terms (rollouts, streams) apart.
inline constexpr std::uint64_t kRolloutSalt = 0x5A17, kStreamSalt = 0x57AE;
std::vector<std::size_t> draw_rollout_starts(const RolloutSet& set, int h, int K, int count, std::uint64_t seed,
                                             int epoch, std::size_t batch, std::uint64_t salt = kRolloutSalt);

// Streaming networks (racer-s, NetSpec.streaming) carry their LSTM state from step to step, so
// their rollouts above carry it too: the true rows before a start row warm the state up from zero
// (the seq_len rows the evaluator's warm-up gives it), then ONE LSTM step per simulated step.
//
// Their data loss is taught on streams as well (instead of windows, which would only ever show the
// network a state ten steps old): from start row i0 the state is warmed up on rows
// i0-seq_len .. i0-1 and then carried through the TRUE rows i0 .. i0+steps-1 (teacher forcing),
// each row's acceleration predicted from the state that has read every row before it, and the loss
// is the MSE against RolloutSet::a over the rows where it is defined. Back-propagation through
// time over the whole stretch: the state a stream trains is as old as the stretch is long.
struct StreamConfig {
  int steps = 100;  // rows per stream (10 s at 10 Hz); 0 = off (window training)
  int starts = 8;   // streams per optimiser step
  bool enabled() const { return steps > 0; }
};

struct StreamTerms {
  double mse = 0;         // m^2/s^4, over the scored rows
  std::size_t rows = 0;   // rows scored (target defined)
};

// Valid starts for streams of `steps` rows: [begin + seq_len, end - steps] of a stretch (a stream
// never runs from one file into the next), i.e. valid_start(i0, seq_len + 1, steps - 1);
// std::invalid_argument for others, for a non-streaming spec, or when no row of the streams has a
// target.
StreamTerms stream_loss(const NetSpec& spec, const NetWeights& w, const RolloutSet& set,
                        std::span<const std::size_t> starts, int steps, Precision precision, NetWeights* grad);

}  // namespace racer
