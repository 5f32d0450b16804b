// The trainer's building blocks: its RNG, PyTorch-like initialisation, Adam and the flat weight vector.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <set>

#include "train/adam.h"
#include "train/init.h"
#include "common/rng.h"
#include "train/weight_vector.h"

namespace racer {
namespace {

NetSpec small_spec(int layers = 2, int hidden = 64) {
  NetSpec s;
  s.layers = layers;
  s.hidden = hidden;
  s.dense = 32;
  s.merge = 32;
  return s;
}

TEST(SeededRng, SeedsThroughSplitmix64) {
  // splitmix64's first output from state 0 is the published 0xE220A8397B1DCDAF: the seeding is the
  // standard one, not an accident of this implementation.
  EXPECT_EQ(SeededRng(0).state()[0], 0xE220A8397B1DCDAFULL);
  SeededRng a(7), b(7), c(8);
  for (int i = 0; i < 100; ++i) {
    const auto x = a.next_u64();
    EXPECT_EQ(x, b.next_u64());
    EXPECT_NE(x, c.next_u64());
  }
}

TEST(SeededRng, BelowIsInRangeAndRoughlyUniform) {
  SeededRng rng(3);
  std::vector<int> count(10, 0);
  const int n = 100000;
  for (int i = 0; i < n; ++i) {
    const auto x = rng.below(10);
    ASSERT_LT(x, 10u);
    ++count[x];
  }
  // Chi-square with 9 degrees of freedom: 27.9 is the 0.1 % tail.
  double chi2 = 0;
  for (int c : count) chi2 += (c - n / 10.0) * (c - n / 10.0) / (n / 10.0);
  EXPECT_LT(chi2, 27.9);
  for (int i = 0; i < 1000; ++i) {
    const double u = rng.uniform();
    ASSERT_GE(u, 0.0);
    ASSERT_LT(u, 1.0);
  }
}

TEST(SeededRng, PermutationIsAPermutationAndStateRestores) {
  SeededRng rng(11);
  const auto saved = rng.state();
  const auto p = random_permutation(1000, rng);
  std::set<std::size_t> seen(p.begin(), p.end());
  EXPECT_EQ(seen.size(), 1000u);
  EXPECT_EQ(*seen.begin(), 0u);
  EXPECT_EQ(*seen.rbegin(), 999u);
  EXPECT_FALSE(std::is_sorted(p.begin(), p.end()));
  SeededRng again;
  again.set_state(saved);
  EXPECT_EQ(random_permutation(1000, again), p);
}

TEST(WeightVector, CountsEveryWeightAndRoundTrips) {
  const NetSpec spec = small_spec(2, 64);
  NetWeights w = zero_weights(spec);
  const std::size_t H = 64, D = 32, M = 32;
  const std::size_t expected = 4 * H * (4 + H + 1) + 4 * H * (H + H + 1) + (D * H + D) + (D * 3 + D) +
                               (M * 2 * D + M) + (M + 1);
  EXPECT_EQ(weight_count(w), expected);
  SeededRng rng(1);
  w = init_weights(spec, rng);
  const Eigen::VectorXd flat = flatten(w);
  NetWeights back = zero_weights(spec);
  unflatten(flat, back);
  EXPECT_EQ(flatten(back), flat);
  EXPECT_EQ(back.lstm[1].W_hh, w.lstm[1].W_hh);
  EXPECT_EQ(back.out_b, w.out_b);
  EXPECT_THROW(unflatten(flat.head(flat.size() - 1), back), std::invalid_argument);
}

TEST(Init, PyTorchBoundsAndUniformSpread) {
  const NetSpec spec = small_spec(2, 64);
  SeededRng rng(0);
  const NetWeights w = init_weights(spec, rng);
  const double k = 1.0 / 8.0;  // 1/sqrt(64)
  for (const auto& layer : w.lstm) {
    EXPECT_LE(layer.W_ih.cwiseAbs().maxCoeff(), k);
    EXPECT_LE(layer.W_hh.cwiseAbs().maxCoeff(), k);
    // b = b_ih + b_hh: within 2k, and it does use the wider range.
    EXPECT_LE(layer.b.cwiseAbs().maxCoeff(), 2 * k);
    EXPECT_GT(layer.b.cwiseAbs().maxCoeff(), k);
  }
  // U(-k, k) has mean 0 and variance k^2 / 3; 16384 draws pin the variance to about 1 %.
  const Eigen::MatrixXd& whh = w.lstm[1].W_hh;
  const double mean = whh.mean();
  const double var = (whh.array() - mean).square().mean();
  EXPECT_NEAR(mean, 0.0, 0.005);
  EXPECT_NEAR(var / (k * k / 3.0), 1.0, 0.05);
  EXPECT_LE(w.seq_W.cwiseAbs().maxCoeff(), k);                       // fan_in = H = 64
  EXPECT_LE(w.phy_W.cwiseAbs().maxCoeff(), 1.0 / std::sqrt(3.0));    // fan_in = 3
  EXPECT_GT(w.phy_W.cwiseAbs().maxCoeff(), 1.0 / 8.0);               // and not the LSTM's bound
  EXPECT_LE(w.merge_W.cwiseAbs().maxCoeff(), 1.0 / 8.0);             // fan_in = 2D = 64
  EXPECT_LE(w.out_W.cwiseAbs().maxCoeff(), 1.0 / std::sqrt(32.0));   // fan_in = M = 32
  SeededRng same(0), other(1);
  EXPECT_EQ(flatten(init_weights(spec, same)), flatten(w));
  EXPECT_NE(flatten(init_weights(spec, other)), flatten(w));
}

TEST(Adam, FirstStepMatchesHandComputation) {
  // After one step the bias corrections make m_hat = g and v_hat = g^2, so each parameter moves by
  // lr * g / (|g| + eps): the hand computation of torch.optim.Adam's first step.
  AdamConfig c;
  c.lr = 0.1;
  Adam adam(c, 3);
  Eigen::VectorXd p(3), g(3);
  p << 1.0, -2.0, 0.5;
  g << 2.0, -0.5, 0.0;
  adam.step(p, g);
  EXPECT_NEAR(p(0), 1.0 - 0.1 * 2.0 / (2.0 + 1e-8), 1e-15);
  EXPECT_NEAR(p(1), -2.0 + 0.1 * 0.5 / (0.5 + 1e-8), 1e-15);
  EXPECT_EQ(p(2), 0.5);
  EXPECT_EQ(adam.state().t, 1);
  EXPECT_NEAR(adam.state().m(0), 0.2, 1e-15);
  EXPECT_NEAR(adam.state().v(0), 0.004, 1e-15);
  // Second step, by hand: m = 0.9*0.2 + 0.1*2 = 0.38, v = 0.999*0.004 + 0.001*4 = 0.007996.
  adam.step(p, g);
  const double step = 0.1 / (1 - 0.81) * 0.38 / (std::sqrt(0.007996) / std::sqrt(1 - 0.998001) + 1e-8);
  EXPECT_NEAR(p(0), 1.0 - 0.1 * 2.0 / (2.0 + 1e-8) - step, 1e-14);
}

TEST(Adam, ConvergesToTheMinimumOfAQuadratic) {
  // f(p) = sum c_i (p_i - t_i)^2 with very different curvatures: Adam's per-coordinate scaling
  // reaches the known minimum t in every coordinate.
  Eigen::VectorXd c(4), t(4), p = Eigen::VectorXd::Zero(4);
  c << 0.01, 1.0, 100.0, 5.0;
  t << 3.0, -1.0, 0.25, 2.0;
  AdamConfig cfg;
  cfg.lr = 0.01;
  Adam adam(cfg, 4);
  for (int i = 0; i < 20000; ++i) {
    const Eigen::VectorXd g = 2.0 * c.cwiseProduct(p - t);
    adam.step(p, g);
  }
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(p(i), t(i), 1e-3) << "coordinate " << i;
  AdamState bad;
  bad.m = Eigen::VectorXd::Zero(3);
  bad.v = Eigen::VectorXd::Zero(3);
  EXPECT_THROW(adam.set_state(bad), std::invalid_argument);
}

}  // namespace
}  // namespace racer
