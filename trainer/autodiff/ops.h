#pragma once
// The differentiable operations. Layout convention: features are rows, the batch is columns, so
// a dense layer is W X + b 1^T. Every op records one node on the tape; its forward and backward
// rules sit next to each other in ops.cpp. Shapes are checked (std::invalid_argument), since a
// silent broadcast would give wrong gradients.
#include "autodiff/tape.h"

namespace racer::ad {

template <class S> Var matmul(Tape<S>& t, Var a, Var b);                // A B
template <class S> Var add(Tape<S>& t, Var a, Var b);                   // A + B
template <class S> Var sub(Tape<S>& t, Var a, Var b);                   // A - B
template <class S> Var mul(Tape<S>& t, Var a, Var b);                   // A .* B (Hadamard)
template <class S> Var affine(Tape<S>& t, Var a, S scale, S shift);     // scale A + shift
template <class S> Var lincomb(Tape<S>& t, Var a, S sa, Var b, S sb);   // sa A + sb B
template <class S> Var add_bias(Tape<S>& t, Var a, Var bias);           // A + b 1^T
template <class S> Var tanh(Tape<S>& t, Var a);
template <class S> Var sigmoid(Tape<S>& t, Var a);
template <class S> Var relu(Tape<S>& t, Var a);                         // relu'(0) = 0, as torch
template <class S> Var square(Tape<S>& t, Var a);
template <class S> Var reciprocal(Tape<S>& t, Var a);                   // 1 ./ A (A must not be 0)
template <class S> Var sqrt(Tape<S>& t, Var a);                         // sqrt(A) (A must be > 0)
template <class S> Var slice_rows(Tape<S>& t, Var a, int row0, int rows);
template <class S> Var slice_cols(Tape<S>& t, Var a, int col0, int cols);
template <class S> Var concat_rows(Tape<S>& t, Var a, Var b);          // [A; B]
template <class S> Var concat_cols(Tape<S>& t, const std::vector<Var>& parts);  // [A0 A1 ...]
template <class S> Var tile_cols(Tape<S>& t, Var a, int copies);       // [A A ... A]
template <class S> Var sum(Tape<S>& t, Var a);                          // 1 x 1
template <class S> Var mean(Tape<S>& t, Var a);                         // 1 x 1

// Fused LSTM cell, gate order (i, f, g, o) as in models/net_spec.h:
//   i = sig(z_i), f = sig(z_f), g = tanh(z_g), o = sig(z_o); c = f c_prev + i g; h = o tanh(c).
// z is 4H x B; c_prev is H x B or absent (zero initial state). Returns [h; c] (2H x B): one pass
// over the gates instead of ~12 primitive ops. tests/autodiff checks it against lstm_cell_primitive.
template <class S> Var lstm_cell(Tape<S>& t, Var z, Var c_prev);

// Fused LSTM layer: `steps` cells from the zero state. zx (4H x >= steps*batch) holds the
// input-to-hidden pre-activations W_ih x_s + b of step s in column block s (one matrix product
// for all steps); W_hh is 4H x H. Returns [H_all; C_all] (2H x steps*B), block s = step s.
// Its backward rule runs the recurrence once and forms d W_hh in one matrix product over all
// steps instead of one per step. tests/autodiff checks it against a loop of lstm_cell_primitive.
template <class S> Var lstm_layer(Tape<S>& t, Var zx, Var W_hh, int batch, int steps);

}  // namespace racer::ad
