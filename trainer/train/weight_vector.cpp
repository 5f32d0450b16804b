#include "train/weight_vector.h"

#include <stdexcept>
#include <string>

namespace racer {
namespace {

// Visits every parameter block in the documented order; F gets a mutable Eigen block of doubles.
template <class W, class F>
void for_each_block(W& w, F&& f) {
  for (auto& layer : w.lstm) {
    f(layer.W_ih);
    f(layer.W_hh);
    f(layer.b);
  }
  f(w.seq_W);
  f(w.seq_b);
  f(w.phy_W);
  f(w.phy_b);
  f(w.merge_W);
  f(w.merge_b);
  f(w.out_W);
  f(w.out_b);
}

}  // namespace

NetWeights zero_weights(const NetSpec& spec) {
  const int H = spec.hidden, D = spec.dense, M = spec.merge;
  NetWeights w;
  w.lstm.resize(static_cast<std::size_t>(spec.layers));
  for (int l = 0; l < spec.layers; ++l) {
    auto& layer = w.lstm[static_cast<std::size_t>(l)];
    layer.W_ih = Eigen::MatrixXd::Zero(4 * H, l == 0 ? NetSpec::kSeqFeatures : H);
    layer.W_hh = Eigen::MatrixXd::Zero(4 * H, H);
    layer.b = Eigen::VectorXd::Zero(4 * H);
  }
  w.seq_W = Eigen::MatrixXd::Zero(D, H);
  w.seq_b = Eigen::VectorXd::Zero(D);
  w.phy_W = Eigen::MatrixXd::Zero(D, NetSpec::kPhyFeatures);
  w.phy_b = Eigen::VectorXd::Zero(D);
  w.merge_W = Eigen::MatrixXd::Zero(M, 2 * D);
  w.merge_b = Eigen::VectorXd::Zero(M);
  w.out_W = Eigen::MatrixXd::Zero(1, M);
  w.out_b = Eigen::VectorXd::Zero(1);
  return w;
}

std::size_t weight_count(const NetWeights& w) {
  std::size_t n = 0;
  for_each_block(w, [&](const auto& m) { n += static_cast<std::size_t>(m.size()); });
  return n;
}

Eigen::VectorXd flatten(const NetWeights& w) {
  Eigen::VectorXd flat(static_cast<Eigen::Index>(weight_count(w)));
  Eigen::Index at = 0;
  for_each_block(w, [&](const auto& m) {
    flat.segment(at, m.size()) = m.reshaped();
    at += m.size();
  });
  return flat;
}

void unflatten(const Eigen::VectorXd& flat, NetWeights& w) {
  const auto n = static_cast<Eigen::Index>(weight_count(w));
  if (flat.size() != n) {
    throw std::invalid_argument("unflatten: " + std::to_string(flat.size()) + " values for " +
                                std::to_string(n) + " weights");
  }
  Eigen::Index at = 0;
  for_each_block(w, [&](auto& m) {
    m.reshaped() = flat.segment(at, m.size());
    at += m.size();
  });
}

}  // namespace racer
