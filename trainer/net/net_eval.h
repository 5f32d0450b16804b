#pragma once
// The network of models/net_spec.h evaluated on the tape without a loss: its predictions, and the
// exact derivatives of the predicted acceleration w.r.t. the physical state. Training's RDC
// analysis and compare use them, and the verifier re-checks its counterexamples with them, so they
// sit below both train/ and certify/.
//
// Derivative conventions (docs/autodiff.md): the state coordinates are (v, s, r), r = vl - v.
//   da/dv  at fixed s and r (the leader's speed moves with v),
//   da/ds  at fixed v and r,
//   da/dr  at fixed v and s (the leader's speed changes).
// kPhy differentiates only X_phy, whose inputs (v, s, r) are independent: the paper's and the
// reference's RACER derivative. kTotal also moves the current state's row of the window by the
// same state change ([s, v, vl, r] += [0, dv, dv, 0], [ds, 0, 0, 0], [0, 0, dr, dr]); kWindow moves
// every row of the window (a persistent change of state). These are the reference's "last" and
// "win" derivatives. With NetSpec::seq_sees_current == false the LSTM never reads the current row,
// so kTotal == kPhy exactly.
//
// All functions are thread-safe (one internal tape per thread), so a trainer may evaluate batch
// shards on several threads and average. Shapes are validated: std::invalid_argument on mismatch.
#include <Eigen/Core>

#include "models/net_spec.h"
#include "net/net_batch.h"

namespace racer {

// Predicted accelerations (B).
Eigen::VectorXd net_predict(const NetSpec& spec, const NetWeights& w, const NetBatch& batch);

enum class InputDerivative {
  kPhy,     // X_phy only
  kTotal,   // X_phy + current window row
  kWindow,  // X_phy + every window row changed together: the persistent-state sensitivity
};
// Exact input derivatives, B x 3: columns da/dv, da/ds, da/dr (physical units, conventions above).
Eigen::MatrixXd net_input_derivatives(const NetSpec& spec, const NetWeights& w, const NetBatch& batch,
                                      InputDerivative which);

}  // namespace racer
