// Time of one training step's differentiable core: net_loss with the gradient w.r.t. every weight,
// on one batch of 64 windows of 10 states, with the reference's layer sizes (dense 32, merge 32).
// The reference (PyTorch, 1 thread) needs ~5.5 ms per batch step for RACER 2x64, val included
// (../shared/reference/epoch_time.sh). Run: bench_net_loss [--benchmark_filter=...]
#include <benchmark/benchmark.h>

#include <cmath>
#include <random>

#include "train/init.h"
#include "train/net_loss.h"
#include "train/rollout_loss.h"

namespace {

using namespace racer;

NetSpec spec_for(int layers) {
  NetSpec s;
  s.layers = layers;
  s.hidden = 64;
  s.seq_len = 10;
  s.dense = 32;
  s.merge = 32;
  s.seq_mean = {25, 15, 15, 0};
  s.seq_std = {8, 5, 5, 1.5};
  s.phy_mean = {15, 25, 0};
  s.phy_std = {5, 8, 1.5};
  return s;
}

NetBatch make_batch(const NetSpec& s, int B, std::mt19937& rng) {
  std::uniform_real_distribution<double> us(10, 40), uv(5, 25), ur(-3, 3), ua(-2, 2);
  NetBatch b;
  const int rows = s.history_length();
  b.seq.resize(B, rows * 4);
  b.phy.resize(B, 3);
  b.target.resize(B);
  b.target_physics.resize(B);
  for (int i = 0; i < B; ++i) {
    for (int k = 0; k < rows; ++k) {
      const double sp = us(rng), v = uv(rng), vl = v + ur(rng);
      b.seq.block(i, k * 4, 1, 4) << sp, v, vl, vl - v;
    }
    const int last = (rows - 1) * 4;
    b.phy.row(i) << b.seq(i, last + 1), b.seq(i, last), b.seq(i, last + 3);
    b.target(i) = ua(rng);
    b.target_physics(i) = ua(rng);
  }
  return b;
}

// args: layers, loss kind (0 mse, 1 pinn, 2 racer), derivative (0 phy, 1 total, 2 window), with
// gradient, float arithmetic
void BM_NetLoss(benchmark::State& state) {
  const NetSpec s = spec_for(static_cast<int>(state.range(0)));
  std::mt19937 rng(0);
  SeededRng init_rng(0);
  const NetWeights w = init_weights(s, init_rng);  // the trainer's own (PyTorch-like) initialisation
  const NetBatch b = make_batch(s, 64, rng);
  LossConfig cfg;
  cfg.kind = static_cast<LossKind>(state.range(1));
  cfg.derivative = state.range(2) == 0   ? RdcDerivative::kPhy
                   : state.range(2) == 1 ? RdcDerivative::kTotal
                                         : RdcDerivative::kWindow;
  const bool with_grad = state.range(3) != 0;
  cfg.precision = state.range(4) != 0 ? Precision::kFloat : Precision::kDouble;
  NetWeights g;
  for (auto _ : state) {
    const LossTerms t = net_loss(s, w, b, cfg, with_grad ? &g : nullptr);
    benchmark::DoNotOptimize(t.total);
  }
}

void args(benchmark::internal::Benchmark* bm) {
  bm->ArgNames({"layers", "kind", "total", "grad", "float"});
  for (int layers : {2, 5})
    for (int fl : {1, 0}) {
      bm->Args({layers, 0, 0, 1, fl});  // NN step
      bm->Args({layers, 2, 0, 1, fl});  // RACER (X_phy) step
      bm->Args({layers, 2, 1, 1, fl});  // RACER (total derivative) step
      bm->Args({layers, 2, 2, 1, fl});  // RACER (window derivative, racer-m's) step
      bm->Args({layers, 2, 0, 0, fl});  // RACER validation loss (no gradient)
    }
  bm->Unit(benchmark::kMicrosecond);
}
BENCHMARK(BM_NetLoss)->Apply(args);

// The rollout term that rollout training adds to a step (train/rollout_loss.h): `starts` K-step
// closed-loop rollouts with the gradient, in float, on a smooth synthetic follower. Compare with
// BM_NetLoss's NN step (64 windows) to see what a step costs with --rollout-steps K.
// args: layers, K, starts
void BM_RolloutLoss(benchmark::State& state) {
  const NetSpec s = spec_for(static_cast<int>(state.range(0)));
  const int K = static_cast<int>(state.range(1));
  SeededRng init_rng(0);
  const NetWeights w = init_weights(s, init_rng);
  RolloutSet set;
  for (int i = 0; i < 2000; ++i) {
    const double t = 0.1 * i;
    set.vl.push_back(15 + 3 * std::sin(0.05 * t));
    set.v.push_back(15 + 3 * std::sin(0.05 * t - 0.3));
    set.s.push_back(25 + 2 * std::cos(0.05 * t));
  }
  const auto starts = draw_rollout_starts(set, s.history_length(), K, static_cast<int>(state.range(2)), 0, 1, 0);
  NetWeights g;
  for (auto _ : state) {
    const RolloutTerms t = rollout_loss(s, w, set, starts, K, Precision::kFloat, &g);
    benchmark::DoNotOptimize(t.spacing_mse);
  }
  state.counters["model_calls"] = static_cast<double>(K) * static_cast<double>(starts.size());
}
BENCHMARK(BM_RolloutLoss)
    ->ArgNames({"layers", "K", "starts"})
    ->Args({2, 10, 16})
    ->Args({2, 40, 16})
    ->Args({2, 80, 8})
    ->Args({2, 160, 8})
    ->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
