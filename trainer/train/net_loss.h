#pragma once
// The differentiable core of NN / PINN / RACER training (paper §5.2-5.4): the network of
// models/net_spec.h on a batch, its loss, the exact gradient of the loss w.r.t. every weight, and
// the exact derivatives of the predicted acceleration w.r.t. the physical state (RDC analysis).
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
#include <array>

#include <Eigen/Core>

#include "models/net_spec.h"

namespace racer {

// B windows, physical units. seq rows are windows, columns history_length()*4 laid out oldest row
// first: [s, v, vl, r] per row; phy is (v, s, r) of the CURRENT state (the last row).
// target: measured acceleration (B). target_physics: PINN's physics' acceleration (B; needed
// by kPinn, optional otherwise: when present, LossTerms::mse_physics is reported for every kind).
struct NetBatch {
  Eigen::MatrixXd seq;
  Eigen::MatrixXd phy;
  Eigen::VectorXd target;
  Eigen::VectorXd target_physics;
};

enum class LossKind { kMse, kPinn, kRacer };
enum class RdcDerivative {
  kPhy,    // d a / d X_phy only (the paper's and reference's RACER)
  kTotal,  // total derivative w.r.t. the current state: X_phy AND the current row of the window
  kWindow, // every row of the window moved together: a persistent change of state. Penalising it
           // discourages the positive feedback (e.g. "has been faster -> accelerate more") that a
           // constraint on the current state alone leaves to the history branch.
};

// Arithmetic inside net_loss. kFloat runs the same graph in single precision (about twice the
// SIMD throughput) and returns double results; the gradient checks run in kDouble.
enum class Precision { kDouble, kFloat };

struct LossConfig {
  LossKind kind = LossKind::kMse;
  double alpha = 0.7;                  // kPinn: alpha MSE + (1 - alpha) MSE to OVRV
  std::array<double, 3> lambda{1, 1, 1};  // kRacer: weights of the v, s, r penalties
  RdcDerivative derivative = RdcDerivative::kPhy;  // kRacer: which derivative is penalised
  Precision precision = Precision::kDouble;
  // kRacer: the weight of the batch's own MSE in total. A streaming network (racer-s) sets 0: its
  // windows then carry only the penalties, and its data term comes from its streams (trainer.h).
  double mse_weight = 1.0;
  // racer-phys only (NetSpec.physics): the weight of the equilibrium anchor, mean over the batch's
  // speeds of the squared correction at the physics' equilibrium (equilibrium_batch below). 0 = off.
  double equilibrium_weight = 0.0;
};

// rdc_* = mean ReLU(da/dv), mean ReLU(-da/ds), mean ReLU(-da/dr) with cfg.derivative. They are
// computed (and reported) for every kind, but enter total (and the gradient) only for kRacer.
// rollout: the rollout spacing MSE (m^2, train/rollout_loss.h) when rollout training is on; it is
// filled by the trainer (net_loss never sets it) and enters total with the rollout weight.
struct LossTerms {
  double total = 0, mse = 0, mse_physics = 0, rdc_v = 0, rdc_s = 0, rdc_r = 0, rollout = 0;
  double equilibrium = 0;  // racer-phys: mean squared correction at the physics' equilibrium, (m/s^2)^2
};

// Loss on the batch; if grad != nullptr, fills it (same shapes as weights) with d total / d weights.
LossTerms net_loss(const NetSpec& spec, const NetWeights& w, const NetBatch& batch, const LossConfig& cfg,
                   NetWeights* grad);

// racer-phys's equilibrium anchor. Why: a one-step acceleration fit barely sees the equilibrium
// gap (a bias of 0.05 m/s^2 is noise in one step and metres of spacing after a few seconds of
// following), while the trajectory-calibrated law under the correction was fitted on exactly that.
// Left free, the correction moved the held-out runs' steady-state gap by about a metre from the
// physics' (Mercedes GLE p22: 14.7 m against the physics' 13.6 m, the car 12.9 m). The anchor asks
// the correction to vanish where an ACC holds its set gap behind a leader at its own speed, a state the
// physics already gets right, and leaves it free everywhere else.
// The batch: for every window of `batch`, its current speed v at the physics' equilibrium (OVRV: s =
// eta + tau v; the ACC law: s = s0 + T v), r = 0, with every row of the window that same state (so
// the change-reading LSTM sees no change). The term is the squared correction there: for OVRV the
// prediction (its acceleration is 0 at its equilibrium), for the ACC law B tanh(c / B) before its
// arbitration (so it keeps its gradient where the set speed or a limit binds).
// Needs spec.physics (std::invalid_argument otherwise).
NetBatch equilibrium_batch(const NetSpec& spec, const NetBatch& batch);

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

// The tapes keep their largest graph for reuse; this frees the calling thread's (e.g. the
// training tapes before the test analysis, so the two phases' peaks do not add up).
void release_thread_tapes();

// Throws std::invalid_argument naming the first weight whose shape disagrees with spec.
void check_net_weights(const NetSpec& spec, const NetWeights& w);

}  // namespace racer
