#include "train/init.h"

#include <cmath>

#include "train/weight_vector.h"

namespace racer {
namespace {

template <class M>
void fill_uniform(M& m, double bound, SeededRng& rng) {
  // Column-major order, like flatten(): the draw order is part of what a seed means.
  for (Eigen::Index j = 0; j < m.cols(); ++j)
    for (Eigen::Index i = 0; i < m.rows(); ++i) m(i, j) = rng.uniform(-bound, bound);
}

}  // namespace

NetWeights init_weights(const NetSpec& spec, SeededRng& rng) {
  NetWeights w = zero_weights(spec);
  const double lstm_bound = 1.0 / std::sqrt(static_cast<double>(spec.hidden));
  for (auto& layer : w.lstm) {
    fill_uniform(layer.W_ih, lstm_bound, rng);
    fill_uniform(layer.W_hh, lstm_bound, rng);
    Eigen::VectorXd b_ih(layer.b.size()), b_hh(layer.b.size());
    fill_uniform(b_ih, lstm_bound, rng);
    fill_uniform(b_hh, lstm_bound, rng);
    layer.b = b_ih + b_hh;
  }
  auto linear = [&](Eigen::MatrixXd& W, Eigen::VectorXd& b) {
    const double bound = 1.0 / std::sqrt(static_cast<double>(W.cols()));
    fill_uniform(W, bound, rng);
    fill_uniform(b, bound, rng);
  };
  linear(w.seq_W, w.seq_b);
  linear(w.phy_W, w.phy_b);
  linear(w.merge_W, w.merge_b);
  linear(w.out_W, w.out_b);
  return w;
}

}  // namespace racer
