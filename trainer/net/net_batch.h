#pragma once
// A batch of windows for the network of models/net_spec.h, and the checks every user of the
// network's graph makes before recording it (training losses, predictions, input derivatives, the
// verifier's re-checks). Shapes are validated: std::invalid_argument on mismatch.
#include <Eigen/Core>

#include "models/net_spec.h"

namespace racer {

// B windows, physical units. seq rows are windows, columns history_length()*4 laid out oldest row
// first: [s, v, vl, r] per row; phy is (v, s, r) of the CURRENT state (the last row).
// target: measured acceleration (B). target_physics: the physics' acceleration that PINN's loss
// blends in (B; the losses of train/net_loss.h say when they need it).
struct NetBatch {
  Eigen::MatrixXd seq;
  Eigen::MatrixXd phy;
  Eigen::VectorXd target;
  Eigen::VectorXd target_physics;
};

// Rows [at, at + len) of every member that is present.
NetBatch batch_rows(const NetBatch& b, Eigen::Index at, Eigen::Index len);

// Throws std::invalid_argument when a size is below 1 or a normalisation std is not finite and > 0.
void check_net_spec(const NetSpec& spec);

// Throws std::invalid_argument naming the first weight whose shape disagrees with spec.
void check_net_weights(const NetSpec& spec, const NetWeights& w);

}  // namespace racer
