// A randomly initialised network (runtime/net_model.h) of any kind for benchmarks that time
// inference: its speed depends only on the layer sizes and the kind's layout (window, past-only
// window, change-reading window, stream, physics head), not on the weights' values, so the benchmarks need a model
// of the right shape without a trained one. Sequence length 10, dense/merge 32 and fixed
// normalisation (the reference's sizes); weights uniform in [-weight_range, weight_range] drawn
// from mt19937_64 seeded with 1, in a fixed order, so every run builds the same model; monotone
// kinds get the sign pattern by projection.
#pragma once

#include <random>
#include <string>
#include <utility>

#include <Eigen/Core>

#include "models/net_monotone.h"
#include "runtime/net_model.h"

namespace racer::bench {

inline NetModel random_model(const std::string& kind, int layers, int hidden, double weight_range,
                             NetPrecision precision = NetPrecision::kFloat) {
  NetSpec spec;
  spec.layers = layers;
  spec.hidden = hidden;
  spec.seq_len = 10;
  spec.dense = 32;
  spec.merge = 32;
  const bool phys = kind == "racer-phys";
  spec.seq_sees_current = kind != "racer-past" && kind != "racer-m" && kind != "racer-s" && !phys;
  spec.monotone = kind == "racer-m" || kind == "racer-mi" || kind == "racer-s" || phys;
  spec.seq_increments = kind == "racer-mi" || phys;
  spec.streaming = kind == "racer-s";
  // racer-phys: an OVRV of the OpenACC fits' size under a 1 m/s^2 correction, fading outside the
  // normalisation's one-sigma box (its cost is the head's few flops on top of the network).
  if (phys) spec.physics = make_physics_head(0.2, 0.4, 4.0, 1.2, 1.0, {9, 15, -1}, {21, 35, 1});
  spec.seq_mean = {25.0, 15.0, 15.0, 0.0};
  spec.seq_std = {10.0, 6.0, 6.0, 1.0};
  spec.phy_mean = {15.0, 25.0, 0.0};
  spec.phy_std = {6.0, 10.0, 1.0};
  spec.inc_mean = {0.0, 0.0, 0.0, 0.0};
  spec.inc_std = {0.2, 0.1, 0.1, 0.1};
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> u(-weight_range, weight_range);
  auto mat = [&](Eigen::Index r, Eigen::Index c) {
    Eigen::MatrixXd m(r, c);
    for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = u(rng);
    return m;
  };
  const Eigen::Index H = hidden;
  NetWeights w;
  for (int l = 0; l < layers; ++l) w.lstm.push_back({mat(4 * H, l == 0 ? 4 : H), mat(4 * H, H), mat(4 * H, 1)});
  w.seq_W = mat(32, H);
  w.seq_b = mat(32, 1);
  w.phy_W = mat(32, 3);
  w.phy_b = mat(32, 1);
  w.merge_W = mat(32, 64);
  w.merge_b = mat(32, 1);
  w.out_W = mat(1, 32);
  w.out_b = mat(1, 1);
  if (spec.monotone) project_monotone(w);
  return NetModel(kind, spec, std::move(w), precision);
}

// The paper's RACER layout (the window model SUMO runs were measured with).
inline NetModel random_racer_model(int layers, int hidden, double weight_range,
                                   NetPrecision precision = NetPrecision::kFloat) {
  return random_model("racer", layers, hidden, weight_range, precision);
}

}  // namespace racer::bench
