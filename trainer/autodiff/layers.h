#pragma once
// Building blocks made of taped primitive ops: the LSTM cell spelled out gate by gate, and the
// forward-mode tangents (Jacobian-vector products) of tanh, sigmoid and the LSTM cell.
//
// Tangents carry k input directions at once as k column blocks: a value is R x B, its tangent
// R x kB with block j = d value / d (direction j). Because tangents are recorded as ordinary ops,
// reverse mode through them yields the gradient of any function of the derivatives (the RACER
// penalty) exactly; see docs/autodiff.md.
#include "autodiff/ops.h"

namespace racer::ad {

template <class S>
struct LstmCellVars {
  Var h, c;           // H x B
  Var i, f, g, o;     // activated gates, H x B
  Var tanh_c;         // tanh(c)
};

// The same cell as the fused lstm_cell op, built from primitives (slice, sigmoid, tanh, mul, add).
// Used where the gates are needed as nodes (tangent steps) and as the fused op's test oracle.
template <class S>
LstmCellVars<S> lstm_cell_primitive(Tape<S>& t, Var z, Var c_prev);

// d tanh(x) = (1 - y^2) dx with y = tanh(x); dx is R x kB, y is R x B.
template <class S>
Var tanh_jvp(Tape<S>& t, Var y, Var dx, int k);
// d sig(x) = y (1 - y) dx with y = sig(x).
template <class S>
Var sigmoid_jvp(Tape<S>& t, Var y, Var dx, int k);

template <class S>
struct LstmTangent {
  Var h, c;  // H x kB
};
// Tangent of one cell step given the tangent of its pre-activation dz (4H x kB) and of the
// previous cell state dc_prev (absent = zero). c_prev absent = zero initial state.
template <class S>
LstmTangent<S> lstm_cell_jvp(Tape<S>& t, const LstmCellVars<S>& cell, Var c_prev, Var dz, Var dc_prev, int k);

}  // namespace racer::ad
