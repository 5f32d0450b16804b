#pragma once
// Hand-made networks for the certifier's tests, each built so that one verdict depends on a known
// mechanism (what splitting the box buys, what the history claim buys).
#include "runtime/net_model.h"
#include "runtime/net_test_util.h"

namespace racer::test {

// A past-only net that is rational (da/ds > 0 everywhere) but whose root-box bound cannot show it:
// its two X_phy units are the same unit u = tanh(c z_s + b), and the merge layer reads 2u - u, so
// da/ds is a positive multiple of u'(z_s). Intervals lose the dependency: over a box the merge's
// tangent is 2 [u'lo, u'hi] - [u'lo, u'hi], whose lower end is negative while u'hi > 2 u'lo, i.e.
// until the box is split fine enough in s. v and r have zero weight (da/dv = da/dr = 0 exactly).
inline NetModel split_needing_net() {
  const NetSpec spec = small_spec(1, 2, 3, 2, 1, /*sees_current=*/false);
  NetWeights w = random_weights(spec, 3, 1.0);
  // z_s = (s - 25) / 9 spans [-2.56, 10.6] on the default box (s = 2..120 m): c z_s + b spans
  // [-1, 1], where u' = sech^2 falls from 1 to 0.42.
  const double z_lo = (2.0 - 25) / 9, z_hi = (120.0 - 25) / 9;
  const double c = 2 / (z_hi - z_lo), b = -1 - c * z_lo;
  w.phy_W.setZero();
  w.phy_W.col(1).setConstant(c);
  w.phy_b.setConstant(b);
  w.merge_W.rightCols(2) << 2.0, -1.0;
  w.merge_W.leftCols(2) *= 0.1;
  w.merge_b.setZero();
  w.out_W.setConstant(1.0);
  return NetModel("racer-past", spec, w);
}

// A net whose da/ds (total) depends on the sign of the LSTM's previous cell state: the forget gate
// reads s, so dc/ds = f' w_fs / std_s * c_prev + (positive). The cell gate g = tanh(0.3 z_s + 2)
// is positive for every row in the box, so c_prev > 0 for in-box histories; under "any history" g
// spans (-1, 1) and c_prev (-1, 1), and then the LSTM's share can outweigh the X_phy path's.
inline NetModel history_sign_net() {
  const NetSpec spec = small_spec(1, 1, 3, 1, 1, /*sees_current=*/true);
  NetWeights w = random_weights(spec, 1, 1.0);
  auto& l = w.lstm[0];
  l.W_ih.setZero();
  l.W_hh.setZero();
  l.W_ih(1, 0) = 4.0;  // f reads s
  l.W_ih(2, 0) = 0.3;  // g reads s
  l.b << 0.0, 0.0, 2.0, 0.0;  // i = o = 1/2 whatever the input
  w.seq_W.setConstant(1.0);
  w.seq_b.setZero();
  w.phy_W << -0.1, 0.05, 0.1;  // (v, s, r): rational on its own
  w.phy_b.setZero();
  w.merge_W << 1.0, 1.0;
  w.merge_b.setZero();
  w.out_W.setConstant(1.0);
  w.out_b.setZero();
  return NetModel("nn", spec, w);
}

}  // namespace racer::test
