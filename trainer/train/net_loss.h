#pragma once
// The losses of NN / PINN / RACER training (paper §5.2-5.4) on the network's graph (net/): the
// loss on a batch and its exact gradient w.r.t. every weight, with the RDC penalties on the exact
// derivatives of the predicted acceleration w.r.t. the physical state.
//
// Derivative conventions: net/net_eval.h (the state coordinates are (v, s, r), r = vl - v; kPhy,
// kTotal and kWindow below are the same three state changes as its InputDerivative). Thread-safe
// (one tape per thread, net/thread_tapes.h), so a trainer may evaluate batch shards on several
// threads and average.
#include <array>

#include <Eigen/Core>

#include "models/net_spec.h"
#include "net/net_batch.h"

namespace racer {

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

}  // namespace racer
