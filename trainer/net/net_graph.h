#pragma once
// Records the network of models/net_spec.h, and optionally the forward-mode tangents of its output
// w.r.t. the physical state, on an autodiff tape. train/net_loss.cpp builds the losses on top of
// it, net_eval.cpp the predictions and input derivatives.
// Templated on the scalar so training may run in float while the gradient checks run in double.
#include <vector>

#include "autodiff/tape.h"
#include "net/net_batch.h"

namespace racer::net_graph {

template <class S>
struct WeightVars {
  struct Lstm {
    ad::Var W_ih, W_hh, b;
  };
  std::vector<Lstm> lstm;
  ad::Var seq_W, seq_b, phy_W, phy_b, merge_W, merge_b, out_W, out_b;
};

// Leaves for every weight (parameters when requires_grad).
template <class S>
WeightVars<S> record_weights(ad::Tape<S>& t, const NetWeights& w, bool requires_grad);

// Which state change the tangents describe (see net/net_eval.h): none, X_phy, X_phy + current row,
// X_phy + every row of the window.
enum class Tangent { kNone, kPhy, kTotal, kWindow };

template <class S>
struct Outputs {
  ad::Var a;   // 1 x B predicted acceleration, m/s^2
  ad::Var da;  // 1 x 3B, column blocks [da/dv | da/ds | da/dr]; absent for Tangent::kNone
};

template <class S>
Outputs<S> record_net(ad::Tape<S>& t, const NetSpec& spec, const WeightVars<S>& w, const NetBatch& batch,
                      Tangent tangent);

// The same network on inputs that are already nodes of the tape, z-scored: x0 is 4 x (seq_len B)
// with column block s = LSTM step s (window row s; for seq_increments the change from row s to
// row s + 1), xp is 3 x B (v, s, r of the current state).
// Rollout training (train/rollout_loss.h) builds them from simulated states, so the gradient
// flows through the model's own past outputs.
template <class S>
Outputs<S> record_net_on(ad::Tape<S>& t, const NetSpec& spec, const WeightVars<S>& w, ad::Var x0, ad::Var xp, int B,
                         Tangent tangent);

// The dense head alone (no tangents): a (1 x B) from the last LSTM layer's hidden state h_last
// (H x B) and the z-scored X_phy xp (3 x B). record_net_on ends with the same head; the streaming
// records (train/rollout_loss.cpp) call it on the state they carry.
template <class S>
ad::Var record_head(ad::Tape<S>& t, const WeightVars<S>& w, ad::Var h_last, ad::Var xp);

// grad (resized like the weights) = d root / d weights after t.backward(root).
template <class S>
void copy_gradients(ad::Tape<S>& t, const WeightVars<S>& w, NetWeights* grad);

// std::invalid_argument when the batch does not fit spec (column counts, target sizes, finite stds).
void check_batch(const NetSpec& spec, const NetBatch& batch, bool need_target, bool need_physics);

}  // namespace racer::net_graph
