#pragma once
// Helpers for the network runtime tests: random networks and states, and an independent reference
// forward pass written vehicle by vehicle straight from the formulas in models/net_spec.h (scalar
// std::tanh, matrix-vector products), against which the batched runtime is checked.
#include <cmath>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "models/car_following_model.h"
#include "models/net_spec.h"

namespace racer::test {

inline NetSpec small_spec(int layers, int hidden, int seq_len, int dense, int merge, bool sees_current) {
  NetSpec spec;
  spec.layers = layers;
  spec.hidden = hidden;
  spec.seq_len = seq_len;
  spec.dense = dense;
  spec.merge = merge;
  spec.seq_sees_current = sees_current;
  // Realistic normalisation (spacing ~25 m, speeds ~15 m/s) so the z-scoring is exercised.
  spec.seq_mean = {25.0, 15.0, 15.2, 0.2};
  spec.seq_std = {9.0, 6.0, 6.1, 1.3};
  spec.phy_mean = {15.0, 25.0, 0.2};
  spec.phy_std = {6.0, 9.0, 1.3};
  // Change statistics for a seq_increments network over random_states' independent rows.
  spec.inc_mean = {0.1, -0.1, 0.05, 0.1};
  spec.inc_std = {23.0, 14.0, 14.0, 2.5};
  return spec;
}

// small_spec with racer-mi's change-reading LSTM.
inline NetSpec increments_spec(int layers, int hidden, int seq_len, int dense, int merge) {
  NetSpec spec = small_spec(layers, hidden, seq_len, dense, merge, true);
  spec.seq_increments = true;
  return spec;
}

// racer-phys (models/physics_head.h): a monotone network whose LSTM reads the changes between past
// rows, under a physics head whose envelope lies inside random_states' range, so states fall inside
// it, on its ramps and beyond them. Ramps (kFadeShare of the slopes): v 5.8 m/s, s 6.4 m, r 2.7 m/s.
inline NetSpec physics_spec(int layers, int hidden, int seq_len, int dense, int merge) {
  NetSpec spec = small_spec(layers, hidden, seq_len, dense, merge, false);
  spec.seq_increments = true;
  spec.monotone = true;
  spec.physics = make_physics_head(0.25, 0.6, 4.0, 1.1, 0.8, {10, 12, -1.5}, {25, 40, 1.5});
  return spec;
}

// Uniform(-scale/sqrt(H), scale/sqrt(H)) like PyTorch's default initialisation; scale > 1 drives the
// gates into saturation so both ends of the activations are tested.
inline NetWeights random_weights(const NetSpec& spec, unsigned seed, double scale = 1.0) {
  std::mt19937_64 rng(seed);
  const double k = scale / std::sqrt(static_cast<double>(spec.hidden));
  std::uniform_real_distribution<double> u(-k, k);
  auto mat = [&](Eigen::Index r, Eigen::Index c) {
    Eigen::MatrixXd m(r, c);
    for (Eigen::Index i = 0; i < r; ++i)
      for (Eigen::Index j = 0; j < c; ++j) m(i, j) = u(rng);
    return m;
  };
  const Eigen::Index H = spec.hidden, D = spec.dense, M = spec.merge;
  NetWeights w;
  for (int l = 0; l < spec.layers; ++l) {
    w.lstm.push_back({mat(4 * H, l == 0 ? 4 : H), mat(4 * H, H), mat(4 * H, 1)});
  }
  w.seq_W = mat(D, H);
  w.seq_b = mat(D, 1);
  w.phy_W = mat(D, 3);
  w.phy_b = mat(D, 1);
  w.merge_W = mat(M, 2 * D);
  w.merge_b = mat(M, 1);
  w.out_W = mat(1, M);
  w.out_b = mat(1, 1);
  return w;
}

// Plausible car-following states: spacing 3..60 m, speed 0..35 m/s, relative speed within +-3 m/s.
inline std::vector<CfState> random_states(std::size_t count, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> s(3.0, 60.0), v(0.0, 35.0), r(-3.0, 3.0);
  std::vector<CfState> out(count);
  for (auto& st : out) {
    st.s = s(rng);
    st.v = v(rng);
    st.vl = st.v + r(rng);
  }
  return out;
}

inline double sigmoid(double x) { return 1.0 / (1.0 + std::exp(-x)); }

// The last hidden state of the stacked LSTM over window rows 0..L-1, or over the changes between
// rows 0..L of a seq_increments window (net_spec.h).
inline Eigen::VectorXd reference_lstm(const NetSpec& spec, const NetWeights& w, const std::vector<CfState>& win) {
  const Eigen::Index H = spec.hidden;
  std::vector<Eigen::VectorXd> seq;
  for (int t = 0; t < spec.seq_len; ++t) {
    const CfState& st = win[static_cast<std::size_t>(t)];
    Eigen::VectorXd x(4);
    if (spec.seq_increments) {
      const CfState& nx = win[static_cast<std::size_t>(t) + 1];
      x << (nx.s - st.s - spec.inc_mean[0]) / spec.inc_std[0], (nx.v - st.v - spec.inc_mean[1]) / spec.inc_std[1],
          (nx.vl - st.vl - spec.inc_mean[2]) / spec.inc_std[2],
          ((nx.vl - nx.v) - (st.vl - st.v) - spec.inc_mean[3]) / spec.inc_std[3];
    } else {
      x << (st.s - spec.seq_mean[0]) / spec.seq_std[0], (st.v - spec.seq_mean[1]) / spec.seq_std[1],
          (st.vl - spec.seq_mean[2]) / spec.seq_std[2], (st.vl - st.v - spec.seq_mean[3]) / spec.seq_std[3];
    }
    seq.push_back(x);
  }
  for (const auto& layer : w.lstm) {
    Eigen::VectorXd h = Eigen::VectorXd::Zero(H), c = Eigen::VectorXd::Zero(H);
    std::vector<Eigen::VectorXd> next;
    for (const auto& x : seq) {
      const Eigen::VectorXd z = layer.W_ih * x + layer.W_hh * h + layer.b;
      for (Eigen::Index k = 0; k < H; ++k) {
        const double i = sigmoid(z(k)), f = sigmoid(z(H + k)), g = std::tanh(z(2 * H + k)),
                     o = sigmoid(z(3 * H + k));
        c(k) = f * c(k) + i * g;
        h(k) = o * std::tanh(c(k));
      }
      next.push_back(h);
    }
    seq = next;
  }
  return seq.back();
}

// The dense head given the LSTM's last hidden state and the current state.
inline double reference_head(const NetSpec& spec, const NetWeights& w, const Eigen::VectorXd& h, const CfState& cur) {
  Eigen::VectorXd x(3);
  x << (cur.v - spec.phy_mean[0]) / spec.phy_std[0], (cur.s - spec.phy_mean[1]) / spec.phy_std[1],
      (cur.vl - cur.v - spec.phy_mean[2]) / spec.phy_std[2];
  Eigen::VectorXd cat(2 * spec.dense);
  cat << (w.seq_W * h + w.seq_b).array().tanh().matrix(), (w.phy_W * x + w.phy_b).array().tanh().matrix();
  const Eigen::VectorXd m = (w.merge_W * cat + w.merge_b).array().tanh().matrix();
  return (w.out_W * m)(0) + w.out_b(0);
}

inline double reference_forward(const NetSpec& spec, const NetWeights& w, const std::vector<CfState>& win) {
  return reference_head(spec, w, reference_lstm(spec, w, win), win.back());
}

// A fresh, empty directory for one test, removed at the end of the test.
class TempDir {
 public:
  TempDir() {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    path_ = std::filesystem::temp_directory_path() /
            ("racer_runtime_" + std::string(info->test_suite_name()) + "_" + info->name() + "_" +
             std::to_string(std::random_device{}()));
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

}  // namespace racer::test
