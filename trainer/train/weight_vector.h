#pragma once
// NetWeights <-> one flat vector, in a fixed order (LSTM layers bottom-up: W_ih, W_hh, b; then
// seq_W, seq_b, phy_W, phy_b, merge_W, merge_b, out_W, out_b; each matrix column-major). Adam, the
// gradient sum over threads and the checkpoint all work on the flat form so none of them needs to
// know the architecture.
#include <cstddef>

#include <Eigen/Core>

#include "models/net_spec.h"

namespace racer {

// Weights of the shapes `spec` prescribes, all zero.
NetWeights zero_weights(const NetSpec& spec);

std::size_t weight_count(const NetWeights& w);
Eigen::VectorXd flatten(const NetWeights& w);
// Writes `flat` into `w`, whose shapes must already be set; throws std::invalid_argument on a size mismatch.
void unflatten(const Eigen::VectorXd& flat, NetWeights& w);

}  // namespace racer
