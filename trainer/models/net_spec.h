#pragma once
// The learned car-following network shared by NN, PINN and RACER (paper §5.2-5.4): only the loss
// differs between them. This header fixes the architecture and the weight layout once, so the
// trainer (train/, with autodiff) and the inference runtime (runtime/, plain Eigen) agree exactly.
//
//   X_seq: L rows of [s, v, vl, r] (z-scored)  -> stacked LSTM -> last hidden h (H)
//          -> dense  tanh(seq_W h + seq_b)                      (D)
//   X_phy: the current (v, s, r) (z-scored)    -> dense  tanh(phy_W x + phy_b)  (D)
//   concat [seq; phy] (2D) -> tanh(merge_W . + merge_b) (M) -> out_W . + out_b -> a (m/s^2)
//
// Normalisation happens inside the network, so derivatives w.r.t. the inputs are in physical units.
// Window layout: the model reads history_length() states, oldest first. With seq_sees_current the
// LSTM reads the last L rows (the current one included), as in the paper and the reference. With
// seq_sees_current == false ("past-only", the total-derivative RACER variant), the LSTM reads the L
// rows before the current one, so the current state enters only through X_phy and the total
// derivative w.r.t. the current state equals the X_phy derivative that the RDC penalty constrains.
// With monotone (past-only as well) the X_phy path is sign-constrained, see models/net_monotone.h.
//
// With seq_increments ("racer-mi") the window has L + 1 rows, the current one last, and LSTM step j
// reads the CHANGE row j+1 - row j (z-scored with inc_mean/inc_std), not the levels: the LSTM sees
// how the state has been moving (the last change included, i.e. the latest acceleration), X_phy
// alone sees where it is. A persistent change of state (every row shifted alike) leaves every
// change unmoved, so the derivative w.r.t. it is the X_phy derivative, which the monotone sign
// pattern fixes for any history of changes; the current row alone still moves the last change.
// With seq_increments AND past-only (racer-phys's network) the window has L + 2 rows: the LSTM reads
// the L changes between rows 0 .. L and the current row L + 1 enters through X_phy alone, so the
// derivative w.r.t. the current state, w.r.t. X_phy and w.r.t. a persistent change of state are one
// and the same, and the sign pattern makes all three rational for any history.
//
// With physics ("racer-phys") the network's output is not the acceleration but the input of
// models/physics_head.h: a bounded correction of the car's calibrated physics, its ACC law (or, in
// files made before it, an OVRV that fades out where the training data ends), applied after out_W,
// in every place that evaluates the network.
#include <array>
#include <optional>
#include <vector>

#include <Eigen/Core>

#include "models/physics_head.h"

namespace racer {

struct NetSpec {
  int layers = 2;       // stacked LSTM layers
  int hidden = 64;      // LSTM hidden size H
  int seq_len = 10;     // L
  int dense = 32;       // D, both branches
  int merge = 32;       // M
  bool seq_sees_current = true;
  // Rational by construction ("racer-m", models/net_monotone.h): the phy path's weights obey a sign
  // pattern that makes da/dv <= 0, da/ds >= 0, da/dr >= 0 for any history. Requires
  // seq_sees_current == false, so that the current state reaches a only through that path.
  bool monotone = false;
  // The LSTM reads the changes between consecutive rows instead of the rows (see above): up to the
  // current row with seq_sees_current (racer-mi), between past rows only without it (racer-phys).
  bool seq_increments = false;
  // Streaming ("racer-s"): the LSTM carries its state from one simulation step to the next, one LSTM
  // step per vehicle and step, instead of re-reading a window. It reads only past states,
  // h_t = LSTM(h_{t-1}, x_{t-1}), and the current state x_t enters only through the monotone X_phy
  // path, so the sign pattern makes a rational in the current state for ANY LSTM state. Requires
  // monotone and the past-only level layout. The window of history_length() = seq_len + 1 rows is
  // the warm-up: from a zero state the LSTM reads its first seq_len rows, so on one window the
  // network is exactly racer-m's function (see CarFollowingModel's recurrent calls).
  bool streaming = false;
  // z-score statistics fitted on the train split: seq features [s, v, vl, r], phy features [v, s, r]
  std::array<double, 4> seq_mean{0, 0, 0, 0}, seq_std{1, 1, 1, 1};
  std::array<double, 3> phy_mean{0, 0, 0}, phy_std{1, 1, 1};
  // seq_increments only: z-score statistics of the per-step changes of [s, v, vl, r] on the train split
  std::array<double, 4> inc_mean{0, 0, 0, 0}, inc_std{1, 1, 1, 1};
  // racer-phys (models/physics_head.h): the output is a bounded correction of this calibrated
  // physics, a = arbitrate(a_gap + B tanh(net / B)) for the ACC law. Requires monotone and past-only.
  std::optional<PhysicsHead> physics;

  static constexpr int kSeqFeatures = 4;
  static constexpr int kPhyFeatures = 3;
  int history_length() const {
    if (seq_increments) return seq_sees_current ? seq_len + 1 : seq_len + 2;
    return seq_sees_current ? seq_len : seq_len + 1;
  }
  // z-score statistics of the LSTM's layer-0 features [s, v, vl, r]: of the levels, or of the changes.
  const std::array<double, 4>& lstm_in_mean() const { return seq_increments ? inc_mean : seq_mean; }
  const std::array<double, 4>& lstm_in_std() const { return seq_increments ? inc_std : seq_std; }
};

// One LSTM layer. Gate order in the 4H rows: input, forget, cell candidate, output (i, f, g, o).
//   z = W_ih x + W_hh h_prev + b;  i = sig(z_i), f = sig(z_f), g = tanh(z_g), o = sig(z_o)
//   c = f * c_prev + i * g;  h = o * tanh(c);  initial h and c are zero.
struct LstmLayerWeights {
  Eigen::MatrixXd W_ih;  // 4H x input (4 for the first layer, H above)
  Eigen::MatrixXd W_hh;  // 4H x H
  Eigen::VectorXd b;     // 4H
};

struct NetWeights {
  std::vector<LstmLayerWeights> lstm;
  Eigen::MatrixXd seq_W;    // D x H
  Eigen::VectorXd seq_b;    // D
  Eigen::MatrixXd phy_W;    // D x 3
  Eigen::VectorXd phy_b;    // D
  Eigen::MatrixXd merge_W;  // M x 2D, columns [seq branch, phy branch]
  Eigen::VectorXd merge_b;  // M
  Eigen::MatrixXd out_W;    // 1 x M
  Eigen::VectorXd out_b;    // 1
};

}  // namespace racer
