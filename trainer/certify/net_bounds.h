#pragma once
// Interval bound propagation of the network of models/net_spec.h: for a box of current states
// (s, v, r), sound enclosures of the acceleration and of its derivatives w.r.t. the current state,
// over every history the claim covers.
//
// Derivatives follow net/net_eval.h exactly: direction v moves v at fixed r (vl moves with v), r moves
// r at fixed v (vl moves alone), s moves s alone; seeds are direction / std, as net/net_graph.cpp
// z-scores inside the network. "total" moves X_phy and, when the LSTM sees the current state, the
// window's current row (Tangent::kTotal); "phy" moves X_phy only (Tangent::kPhy).
//
// Histories. Every LSTM hidden state lies in [-1, 1] (h = o tanh(c), o in (0, 1)), and the cell
// state after t steps satisfies |c_t| < t (|c_t| <= f |cell_{t-1}| + |i g| < |cell_{t-1}| + 1, c_0 = 0).
// With seq_sees_current the current state is LSTM step L (1-based): the previous (h, c) of every
// layer come from L - 1 history steps, so they lie in [-1, 1]^H x [-(L-1), L-1]^H, with zero
// tangent. Past-only (seq_sees_current == false), the LSTM reads the L rows before the current one
// and never the current state: its output is an interval after L steps and has zero tangent.
// A streaming net (NetSpec.streaming, past-only) carries its LSTM state over an unbounded stream, so
// "every history" is every state: the last layer's h anywhere in [-1, 1]^H, whatever the claim.
// The history steps are propagated once per run (not per box): kAny with an unbounded layer-0
// input (gates then span their whole range; upper layers still tighten), kBox with every row in the
// claim box, both intersected with the generic bounds at every step. kBox also carries symbolic
// intervals (sym_interval.h) in the rows' coordinates and takes the tighter enclosure entry by
// entry: plain intervals double in width per LSTM step (wrapping), which left even small boxes
// unprovable for a trained 2x64 net, while the symbolic forms prove its phy constraints there
// (tests/certify/test_net_bounds.cpp).
#include <array>

#include <Eigen/Core>

#include "certify/interval.h"
#include "certify/state_box.h"
#include "models/net_spec.h"

namespace racer {

enum DerivativeIndex { kTotalDerivative = 0, kPhyDerivative = 1 };

struct NetDerivativeBounds {
  iv::Interval a;  // the acceleration, m/s^2
  // d[derivative][direction]: derivative kTotalDerivative / kPhyDerivative; direction in
  // net_input_derivatives' column order: 0 = da/dv, 1 = da/ds, 2 = da/dr.
  std::array<std::array<iv::Interval, 3>, 2> d;
};

class NetBounder {
 public:
  // history_box is only read for HistoryClaim::kBox. spec and weights must outlive the bounder and
  // be valid (NetModel validates them).
  NetBounder(const NetSpec& spec, const NetWeights& weights, HistoryClaim claim, const StateBox& history_box);

  // Not thread-safe (scratch buffers are members, so the hot loop does not allocate).
  NetDerivativeBounds bounds(const StateBox& current);

 private:
  void lstm_current_step(std::size_t layer);

  const NetSpec& spec_;
  const NetWeights& weights_;
  HistoryClaim claim_;
  StateBox history_box_;
  Eigen::Index hidden_, dense_, merge_;
  std::vector<Eigen::MatrixXd> abs_W_ih_;
  Eigen::MatrixXd abs_seq_W_, abs_phy_W_, abs_merge_W_, abs_out_W_;

  // History bounds at the current step (seq_sees_current): per layer W_hh h_prev + b (4H x 1) and
  // c_prev (H x 1). Past-only: the sequence branch's output (D x 1), constant over all boxes.
  std::vector<iv::IMat> history_gate_pre_, prev_cell_;
  iv::IMat past_only_seq_out_;
  iv::IMat phy_pre_tangents_;  // D x 3: phy_W times the X_phy seeds (constant)

  // Scratch, reused by every box so the hot loop does not allocate. Matrices with tangents have
  // columns [value | d/dv, d/ds, d/dr] (and, in the merge, [value | total tangents | phy tangents]).
  std::vector<iv::IMat> layer_inputs_;  // [l]: layer l's input at the current step (l = layers: the last h)
  // One LSTM step: gate pre-activations W_ih x + W_hh h_prev + b with tangents (4H x 4); the gates
  // i, f, g, o (4H x 1), their activations' slopes at the pre-activations, and the gates' tangents.
  iv::IMat gate_pre_, gates_, gate_slopes_, gate_tangents_;
  // The cell c = f c_prev + i g, its tangents, tanh(c) and tanh'(c).
  iv::IMat cell_, cell_tangents_, tanh_cell_, tanh_cell_slopes_;
  // The product rule's two terms (H x 1): the running sum and the next product.
  iv::IMat product_sum_, product_term_;
  // Dense branches: the sequence branch's and the physical branch's pre-activations, the z-scored
  // X_phy, and tanh' of a dense branch at its pre-activation (D x 1).
  iv::IMat seq_dense_pre_, phy_dense_pre_, phy_input_, dense_slopes_;
  // The merge layer's input [sequence branch; physical branch] (2D x 7), its pre-activation, tanh'
  // there, its output, and the network's output (1 x 7).
  iv::IMat merge_input_, merge_pre_, merge_slopes_, merge_out_, output_;
  iv::MatMul interval_matmul_;
};

}  // namespace racer
