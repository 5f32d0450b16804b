#include "autodiff/layers.h"

namespace racer::ad {

template <class S>
LstmCellVars<S> lstm_cell_primitive(Tape<S>& t, Var z, Var c_prev) {
  const int H = static_cast<int>(t.value(z).rows() / 4);
  LstmCellVars<S> r;
  r.i = sigmoid(t, slice_rows(t, z, 0, H));
  r.f = sigmoid(t, slice_rows(t, z, H, H));
  r.g = tanh(t, slice_rows(t, z, 2 * H, H));
  r.o = sigmoid(t, slice_rows(t, z, 3 * H, H));
  const Var ig = mul(t, r.i, r.g);
  r.c = c_prev.valid() ? add(t, mul(t, r.f, c_prev), ig) : ig;
  r.tanh_c = tanh(t, r.c);
  r.h = mul(t, r.o, r.tanh_c);
  return r;
}

template <class S>
Var tanh_jvp(Tape<S>& t, Var y, Var dx, int k) {
  const Var dy_dx = affine(t, square(t, y), S(-1), S(1));  // 1 - y^2
  return mul(t, k == 1 ? dy_dx : tile_cols(t, dy_dx, k), dx);
}

template <class S>
Var sigmoid_jvp(Tape<S>& t, Var y, Var dx, int k) {
  const Var dy_dx = mul(t, y, affine(t, y, S(-1), S(1)));  // y (1 - y)
  return mul(t, k == 1 ? dy_dx : tile_cols(t, dy_dx, k), dx);
}

template <class S>
LstmTangent<S> lstm_cell_jvp(Tape<S>& t, const LstmCellVars<S>& cell, Var c_prev, Var dz, Var dc_prev, int k) {
  const int H = static_cast<int>(t.value(cell.h).rows());
  auto tile = [&](Var v) { return k == 1 ? v : tile_cols(t, v, k); };
  const Var di = sigmoid_jvp(t, cell.i, slice_rows(t, dz, 0, H), k);
  const Var dg = tanh_jvp(t, cell.g, slice_rows(t, dz, 2 * H, H), k);
  const Var d_o = sigmoid_jvp(t, cell.o, slice_rows(t, dz, 3 * H, H), k);
  // dc = df c_prev + f dc_prev + di g + i dg
  Var dc = add(t, mul(t, tile(cell.g), di), mul(t, tile(cell.i), dg));
  if (c_prev.valid()) {
    const Var df = sigmoid_jvp(t, cell.f, slice_rows(t, dz, H, H), k);
    dc = add(t, dc, mul(t, tile(c_prev), df));
    if (dc_prev.valid()) dc = add(t, dc, mul(t, tile(cell.f), dc_prev));
  }
  // dh = do tanh(c) + o (1 - tanh(c)^2) dc
  const Var dh = add(t, mul(t, tile(cell.tanh_c), d_o), mul(t, tile(cell.o), tanh_jvp(t, cell.tanh_c, dc, k)));
  return LstmTangent<S>{dh, dc};
}

#define RACER_AD_INSTANTIATE(S)                                                                     \
  template LstmCellVars<S> lstm_cell_primitive<S>(Tape<S>&, Var, Var);                              \
  template Var tanh_jvp<S>(Tape<S>&, Var, Var, int);                                                \
  template Var sigmoid_jvp<S>(Tape<S>&, Var, Var, int);                                             \
  template LstmTangent<S> lstm_cell_jvp<S>(Tape<S>&, const LstmCellVars<S>&, Var, Var, Var, int);
RACER_AD_INSTANTIATE(float)
RACER_AD_INSTANTIATE(double)
#undef RACER_AD_INSTANTIATE

}  // namespace racer::ad
