#include "net/net_graph.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <stdexcept>
#include <string>

#include "autodiff/layers.h"

namespace racer::net_graph {
namespace {

using ad::Var;

// The three state directions in physical units (see net/net_eval.h), on the window's features
// [s, v, vl, r] and on X_phy's features [v, s, r]. v moves at fixed r, so vl moves with it; r moves
// at fixed v, so vl moves alone.
constexpr double kSeqDir[3][NetSpec::kSeqFeatures] = {{0, 1, 1, 0}, {1, 0, 0, 0}, {0, 0, 1, 1}};
constexpr double kPhyDir[3][NetSpec::kPhyFeatures] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
constexpr int kDirs = 3;

std::string shape(Eigen::Index r, Eigen::Index c) { return std::to_string(r) + "x" + std::to_string(c); }

[[noreturn]] void bad(const std::string& what) { throw std::invalid_argument("net: " + what); }

// The dense head's values: branches, merge, output.
struct HeadVars {
  Var zs, zp, m, a;
};
template <class S>
HeadVars head_vars(ad::Tape<S>& t, const WeightVars<S>& w, Var h_last, Var xp) {
  HeadVars v;
  v.zs = tanh(t, add_bias(t, matmul(t, w.seq_W, h_last), w.seq_b));
  v.zp = tanh(t, add_bias(t, matmul(t, w.phy_W, xp), w.phy_b));
  v.m = tanh(t, add_bias(t, matmul(t, w.merge_W, concat_rows(t, v.zs, v.zp)), w.merge_b));
  v.a = add_bias(t, matmul(t, w.out_W, v.m), w.out_b);
  return v;
}

// racer-phys on the ACC law (models/physics_head.h): out.a is the network's output c; make it
//   a = clamp(min(a_gap + B tanh(c / B), a_speed, a_brake, a_safe), -b_max, a_max)
// on the tape (min(x, y) = x - relu(x - y), clamp through two more relus), differentiable w.r.t. the
// weights AND the state (rollout training moves the state through the law), and the tangents: the
// active piece's slope, which for the gap piece is g_x + sech^2(c/B) dc_x. As for OVRV, tangents
// are only recorded when X_phy is a leaf (one-step batches), so which piece is active is a constant
// of the batch, read off the values. relu'(0) = 0 settles ties the way the values below do.
template <class S>
void apply_acc_head(ad::Tape<S>& t, const PhysicsHead& h, const Var (&x)[3], Var xp, int B, Outputs<S>& out) {
  const AccParams& p = h.acc;
  const Var& v = x[0];
  const Var& s = x[1];
  const Var& r = x[2];
  const auto k = [](double value) { return static_cast<S>(value); };
  const S bound = k(h.bound);
  const Var T = tanh(t, affine(t, out.a, S(1) / bound, S(0)));
  // a_gap = k_s e + k_v r + k_ca_s min(e, 0) + k_ca_v min(r, 0), e = s - s0 - T v.
  const Var e = affine(t, lincomb(t, s, S(1), v, k(-p.T)), S(1), k(-p.s0));
  const Var e_short = relu(t, affine(t, e, S(-1), S(0)));    // -min(e, 0)
  const Var closing = relu(t, affine(t, r, S(-1), S(0)));    // -min(r, 0)
  const Var gap = lincomb(t, lincomb(t, e, k(p.k_s), r, k(p.k_v)), S(1),
                          lincomb(t, e_short, k(-p.k_ca_s), closing, k(-p.k_ca_v)), S(1));
  const Var u = add(t, gap, affine(t, T, bound, S(0)));
  const Var speed = affine(t, v, k(-p.k_set), k(p.k_set * p.v_set));
  // a_max - r^2 / room while closing in (a_max otherwise), room = max(s - s0, 0.1).
  const Var room = affine(t, relu(t, affine(t, s, S(1), k(-p.s0 - kClosingBrakeMinGap))), S(1), k(kClosingBrakeMinGap));
  const Var brake = affine(t, mul(t, square(t, closing), reciprocal(t, room)), S(-1), k(p.a_max));
  // k_safe (v_safe - v), v_safe = sqrt((b t_r)^2 + vl^2 + 2 b max(s - s0, 0)) - b t_r, vl = max(v + r, 0).
  const double bt = p.b_max * kSafeReactionTime;
  const Var vl = relu(t, add(t, v, r));
  const Var radicand = affine(t, lincomb(t, square(t, vl), S(1), relu(t, affine(t, s, S(1), k(-p.s0))), k(2 * p.b_max)),
                              S(1), k(bt * bt));
  const Var safe = affine(t, sub(t, sqrt(t, radicand), v), k(kSafeGain), k(-kSafeGain * bt));
  const Var m1 = sub(t, u, relu(t, sub(t, u, speed)));
  const Var m2 = sub(t, m1, relu(t, sub(t, m1, brake)));
  const Var m3 = sub(t, m2, relu(t, sub(t, m2, safe)));
  const Var c_tangent = out.da;
  out.a = add(t, sub(t, m3, relu(t, affine(t, m3, S(1), k(-p.a_max)))), relu(t, affine(t, m3, S(-1), k(-p.b_max))));
  if (!c_tangent.valid()) return;
  if (t.requires_grad(xp)) {
    throw std::invalid_argument("net: physics-head tangents need X_phy to be an input, not a function of the weights");
  }
  // Per window: 1 where the gap piece is the one acting, and the slope of whichever piece acts
  // (the gap law's own slope g_x where it does), as 1 x 3B rows in the block layout [v | s | r].
  Var sel3, slope3;
  auto& SEL = t.leaf_in_place(1, 3 * B, false, &sel3);
  auto& SLOPE = t.leaf_in_place(1, 3 * B, false, &slope3);
  const auto& U = t.value(u);
  for (int b = 0; b < B; ++b) {
    const double vv = static_cast<double>(t.value(v)(0, b)), ss = static_cast<double>(t.value(s)(0, b)),
                 rr = static_cast<double>(t.value(r)(0, b));
    const double uu = static_cast<double>(U(0, b)), sp = acc_speed_law(p, vv), br = acc_closing_brake(p.s0, p.a_max, ss, rr);
    const double sf = acc_safe_speed_law(p.s0, p.b_max, ss, vv, rr);
    const double m = std::min({uu, sp, br, sf});
    std::array<double, 3> slope{0, 0, 0};
    bool gap_acts = false;
    if (m > p.a_max || m < -p.b_max) {
      // the limit binds: no slope
    } else if (uu <= sp && uu <= br && uu <= sf) {
      gap_acts = true;
      const bool short_gap = ss - p.s0 - p.T * vv < 0, closing_in = rr < 0;
      const double ks = p.k_s + (short_gap ? p.k_ca_s : 0.0);
      slope = {-p.T * ks, ks, p.k_v + (closing_in ? p.k_ca_v : 0.0)};
    } else if (sp <= br && sp <= sf) {
      slope = {-p.k_set, 0, 0};
    } else if (sf < br) {  // the safe speed: k_safe (vl / R - 1), k_safe b / R, k_safe vl / R
      const double lead = std::max(vv + rr, 0.0), spare = std::max(ss - p.s0, 0.0);
      const double R = std::sqrt(bt * bt + lead * lead + 2 * p.b_max * spare);
      slope = {kSafeGain * (lead / R - 1), ss > p.s0 ? kSafeGain * p.b_max / R : 0.0,
               vv + rr > 0 ? kSafeGain * lead / R : 0.0};
      if (!(vv + rr > 0)) slope[0] = -kSafeGain;
    } else if (rr < 0) {  // the closing brake
      const double d = ss - p.s0, here = std::max(d, kClosingBrakeMinGap);
      slope = {0, d > kClosingBrakeMinGap ? rr * rr / (here * here) : 0.0, -2 * rr / here};
    }  // else the brake is not closing (r >= 0): its cap is the constant a_max, no slope
    for (int j = 0; j < 3; ++j) {
      SEL(0, j * B + b) = gap_acts ? S(1) : S(0);
      SLOPE(0, j * B + b) = static_cast<S>(slope[static_cast<std::size_t>(j)]);
    }
  }
  const Var T3 = tile_cols(t, T, 3);
  const Var sech2 = affine(t, square(t, T3), S(-1), S(1));
  out.da = add(t, mul(t, sel3, mul(t, sech2, c_tangent)), slope3);
}

// racer-phys on OVRV (models/physics_head.h): out.a is the network's output c; make it
//   a = a_ovrv + B e tanh(c / B)
// on the tape, differentiable w.r.t. the weights AND the state (rollout training moves the state
// through the physics and the gates), and the tangents
//   da_x = g_x + e sech^2(c/B) dc_x + B tanh(c/B) de_x.
// The tangents are only recorded for inputs that are leaves (one-step batches): e, de_x and g_x are
// then constants of the batch, computed here from xp's values.
template <class S>
void apply_physics_head(ad::Tape<S>& t, const NetSpec& spec, Var xp, int B, Outputs<S>& out) {
  const PhysicsHead& h = *spec.physics;
  // Physical (v, s, r) from the z-scored X_phy.
  Var x[3];
  for (int i = 0; i < 3; ++i) {
    const auto ii = static_cast<std::size_t>(i);
    x[i] = affine(t, slice_rows(t, xp, i, 1), static_cast<S>(spec.phy_std[ii]), static_cast<S>(spec.phy_mean[ii]));
  }
  if (h.law == PhysicsLaw::kAcc) return apply_acc_head(t, h, x, xp, B, out);
  const Var& v = x[0];
  const Var& s = x[1];
  const Var& r = x[2];
  // k1 (s - eta - tau v) + k2 r
  const Var phys = affine(t, lincomb(t, lincomb(t, s, static_cast<S>(h.k1), v, static_cast<S>(-h.k1 * h.tau)), S(1), r,
                                     static_cast<S>(h.k2)),
                          S(1), static_cast<S>(-h.k1 * h.eta));
  // e_x = 1 - u + relu(u - 1), u = (relu(lo - x) + relu(x - hi)) / w: 1 inside, 0 past the ramp.
  Var gate;
  for (int i = 0; i < 3; ++i) {
    const auto ii = static_cast<std::size_t>(i);
    if (!std::isfinite(h.ramp[ii])) continue;
    const S inv_w = static_cast<S>(1.0 / h.ramp[ii]);
    const Var below = relu(t, affine(t, x[i], S(-1), static_cast<S>(h.lo[ii])));
    const Var above = relu(t, affine(t, x[i], S(1), static_cast<S>(-h.hi[ii])));
    const Var u = lincomb(t, below, inv_w, above, inv_w);
    const Var e = add(t, affine(t, u, S(-1), S(1)), relu(t, affine(t, u, S(1), S(-1))));
    gate = gate.valid() ? mul(t, gate, e) : e;
  }
  const S bound = static_cast<S>(h.bound);
  const Var T = tanh(t, affine(t, out.a, S(1) / bound, S(0)));
  const Var corr = affine(t, gate.valid() ? mul(t, gate, T) : T, bound, S(0));
  const Var c_tangent = out.da;
  out.a = add(t, phys, corr);
  if (!c_tangent.valid()) return;
  if (t.requires_grad(xp)) {
    throw std::invalid_argument("net: physics-head tangents need X_phy to be an input, not a function of the weights");
  }
  // Constants per window: e, B de_x and g_x as 1 x 3B rows in the tangents' block layout [v | s | r].
  const auto& X = t.value(xp);
  Var e3, bde3, g3;
  auto& E = t.leaf_in_place(1, 3 * B, false, &e3);
  auto& BDE = t.leaf_in_place(1, 3 * B, false, &bde3);
  auto& G = t.leaf_in_place(1, 3 * B, false, &g3);
  const auto g = h.slopes();
  for (int b = 0; b < B; ++b) {
    double p[3];
    for (int i = 0; i < 3; ++i) {
      const auto ii = static_cast<std::size_t>(i);
      p[i] = static_cast<double>(X(i, b)) * spec.phy_std[ii] + spec.phy_mean[ii];
    }
    const auto e = envelope_gates(h, p[0], p[1], p[2]);
    const double all = e[0] * e[1] * e[2];
    for (int j = 0; j < 3; ++j) {
      const auto jj = static_cast<std::size_t>(j);
      double de = envelope_gate_slope(p[j], h.lo[jj], h.hi[jj], h.ramp[jj]);
      for (std::size_t k = 0; k < 3; ++k)
        if (k != jj) de *= e[k];
      E(0, j * B + b) = static_cast<S>(all);
      BDE(0, j * B + b) = static_cast<S>(h.bound * de);
      G(0, j * B + b) = static_cast<S>(g[jj]);
    }
  }
  const Var T3 = tile_cols(t, T, 3);
  const Var sech2 = affine(t, square(t, T3), S(-1), S(1));
  const Var through_net = mul(t, e3, mul(t, sech2, c_tangent));
  out.da = add(t, add(t, through_net, mul(t, bde3, T3)), g3);
}

}  // namespace

void check_batch(const NetSpec& spec, const NetBatch& batch, bool need_target, bool need_physics) {
  const Eigen::Index B = batch.seq.rows();
  if (B == 0) bad("empty batch");
  const Eigen::Index want = static_cast<Eigen::Index>(spec.history_length()) * NetSpec::kSeqFeatures;
  if (batch.seq.cols() != want)
    bad("batch.seq has " + std::to_string(batch.seq.cols()) + " columns, the window needs " + std::to_string(want) +
        " (history_length " + std::to_string(spec.history_length()) + " x 4)");
  if (batch.phy.rows() != B || batch.phy.cols() != NetSpec::kPhyFeatures)
    bad("batch.phy is " + shape(batch.phy.rows(), batch.phy.cols()) + ", expected " + shape(B, 3));
  if (need_target && batch.target.size() != B)
    bad("batch.target has " + std::to_string(batch.target.size()) + " entries for " + std::to_string(B) + " windows");
  if ((need_physics || batch.target_physics.size() != 0) && batch.target_physics.size() != B)
    bad("batch.target_physics has " + std::to_string(batch.target_physics.size()) + " entries for " + std::to_string(B) +
        " windows" + (need_physics ? " (the PINN loss needs it)" : ""));
}

template <class S>
WeightVars<S> record_weights(ad::Tape<S>& t, const NetWeights& w, bool requires_grad) {
  WeightVars<S> v;
  v.lstm.resize(w.lstm.size());
  for (std::size_t l = 0; l < w.lstm.size(); ++l) {
    v.lstm[l].W_ih = t.leaf(w.lstm[l].W_ih, requires_grad);
    v.lstm[l].W_hh = t.leaf(w.lstm[l].W_hh, requires_grad);
    v.lstm[l].b = t.leaf(w.lstm[l].b, requires_grad);
  }
  v.seq_W = t.leaf(w.seq_W, requires_grad);
  v.seq_b = t.leaf(w.seq_b, requires_grad);
  v.phy_W = t.leaf(w.phy_W, requires_grad);
  v.phy_b = t.leaf(w.phy_b, requires_grad);
  v.merge_W = t.leaf(w.merge_W, requires_grad);
  v.merge_b = t.leaf(w.merge_b, requires_grad);
  v.out_W = t.leaf(w.out_W, requires_grad);
  v.out_b = t.leaf(w.out_b, requires_grad);
  return v;
}

template <class S>
Outputs<S> record_net(ad::Tape<S>& t, const NetSpec& spec, const WeightVars<S>& w, const NetBatch& batch,
                      Tangent tangent) {
  const int B = static_cast<int>(batch.seq.rows());
  const int L = spec.seq_len;
  const int F = NetSpec::kSeqFeatures;
  // Layer-0 input, z-scored: 4 x LB, column block s = LSTM step s (window row s).
  Var x0;
  auto& X0 = t.leaf_in_place(F, L * B, false, &x0);
  // Step s reads window row s (levels), or the change from row s to row s + 1 (seq_increments).
  for (int s = 0; s < L; ++s)
    for (int f = 0; f < F; ++f) {
      const auto fi = static_cast<std::size_t>(f);
      const S mean = static_cast<S>(spec.lstm_in_mean()[fi]), inv = static_cast<S>(1.0 / spec.lstm_in_std()[fi]);
      for (int b = 0; b < B; ++b) {
        const double x = spec.seq_increments ? batch.seq(b, (s + 1) * F + f) - batch.seq(b, s * F + f)
                                             : batch.seq(b, s * F + f);
        X0(f, s * B + b) = (static_cast<S>(x) - mean) * inv;
      }
    }
  // X_phy, z-scored inside the net, so every derivative is in physical units.
  Var xp;
  auto& Xp = t.leaf_in_place(NetSpec::kPhyFeatures, B, false, &xp);
  for (int f = 0; f < NetSpec::kPhyFeatures; ++f) {
    const auto fi = static_cast<std::size_t>(f);
    const S mean = static_cast<S>(spec.phy_mean[fi]), inv = static_cast<S>(1.0 / spec.phy_std[fi]);
    for (int b = 0; b < B; ++b) Xp(f, b) = (static_cast<S>(batch.phy(b, f)) - mean) * inv;
  }
  return record_net_on(t, spec, w, x0, xp, B, tangent);
}

template <class S>
Outputs<S> record_net_on(ad::Tape<S>& t, const NetSpec& spec, const WeightVars<S>& w, Var x0, Var xp, int B,
                         Tangent tangent) {
  const int L = spec.seq_len, H = spec.hidden, D = spec.dense;
  const int F = NetSpec::kSeqFeatures;
  const bool with_tangent = tangent != Tangent::kNone;

  // First LSTM step whose input carries a tangent (L = none). The LSTM reads window rows 0..L-1;
  // the current state is row L-1 when it sees it, row L (X_phy only) when it does not. A change-
  // reading LSTM (seq_increments) has the current row in its last change only, with the same sign
  // (row L - row L-1), and a persistent change of state (kWindow) moves no change at all.
  int t0 = L;
  if (tangent == Tangent::kTotal && spec.seq_sees_current) t0 = L - 1;
  if (tangent == Tangent::kWindow && !spec.seq_increments) t0 = 0;

  Var seq_seed;  // 4 x 3B: block j = direction j in z-scored units (the same at every step)
  if (t0 < L) {
    auto& Sd = t.leaf_in_place(F, kDirs * B, false, &seq_seed);
    for (int j = 0; j < kDirs; ++j)
      for (int f = 0; f < F; ++f)
        Sd.block(f, j * B, 1, B).setConstant(static_cast<S>(kSeqDir[j][f] / spec.lstm_in_std()[static_cast<std::size_t>(f)]));
  }

  // Steps before t0 carry no tangent and run as one fused layer op; steps from t0 on (the last
  // one for kTotal, all for kWindow) are spelled out cell by cell with their tangents.
  std::vector<Var> h_steps(static_cast<std::size_t>(L)), dh_steps(static_cast<std::size_t>(L));
  Var x_all = x0;
  for (std::size_t l = 0; l < w.lstm.size(); ++l) {
    const auto& lw = w.lstm[l];
    // The input-to-hidden products of all steps in one matrix product (the inputs are all known).
    const Var zx = add_bias(t, matmul(t, lw.W_ih, x_all), lw.b);
    Var h, c, dh, dc, layer_h;
    if (t0 > 0) {
      const Var hc = ad::lstm_layer(t, zx, lw.W_hh, B, t0);
      layer_h = slice_rows(t, hc, 0, H);  // H x t0*B: the next layer's input for these steps
      if (t0 < L) {  // the state the spelled-out steps continue from
        h = slice_cols(t, layer_h, (t0 - 1) * B, B);
        c = slice_cols(t, slice_rows(t, hc, H, H), (t0 - 1) * B, B);
      } else {
        h = L == 1 ? layer_h : slice_cols(t, layer_h, (L - 1) * B, B);
      }
    }
    std::vector<Var> parts;
    if (layer_h.valid()) parts.push_back(layer_h);
    for (int s = t0; s < L; ++s) {
      const auto si = static_cast<std::size_t>(s);
      Var z = L == 1 ? zx : slice_cols(t, zx, s * B, B);
      if (h.valid()) z = add(t, z, matmul(t, lw.W_hh, h));
      const Var dx = l == 0 ? seq_seed : dh_steps[si];
      Var dz = matmul(t, lw.W_ih, dx);
      if (dh.valid()) dz = add(t, dz, matmul(t, lw.W_hh, dh));
      const auto cell = ad::lstm_cell_primitive(t, z, c);
      const auto tan = ad::lstm_cell_jvp(t, cell, c, dz, dc, kDirs);
      h = cell.h;
      c = cell.c;
      dh = tan.h;
      dc = tan.c;
      dh_steps[si] = dh;
      parts.push_back(h);
    }
    h_steps.back() = h;
    if (l + 1 < w.lstm.size()) x_all = parts.size() == 1 ? parts[0] : concat_cols(t, parts);
  }
  const Var h_last = h_steps.back(), dh_last = dh_steps.back();

  // Sequence branch, physical branch, merge and output.
  const HeadVars head = head_vars(t, w, h_last, xp);
  const Var zs = head.zs, zp = head.zp, m = head.m;
  Outputs<S> out;
  out.a = head.a;
  const Var dzs = dh_last.valid() ? ad::tanh_jvp(t, zs, matmul(t, w.seq_W, dh_last), kDirs) : Var{};
  Var dzp;
  if (with_tangent) {
    Var phy_seed;
    auto& Pd = t.leaf_in_place(NetSpec::kPhyFeatures, kDirs * B, false, &phy_seed);
    for (int j = 0; j < kDirs; ++j)
      for (int f = 0; f < NetSpec::kPhyFeatures; ++f)
        Pd.block(f, j * B, 1, B).setConstant(static_cast<S>(kPhyDir[j][f] / spec.phy_std[static_cast<std::size_t>(f)]));
    dzp = ad::tanh_jvp(t, zp, matmul(t, w.phy_W, phy_seed), kDirs);
    // Without a sequence tangent only the phy half of merge_W sees a tangent (kPhy: the LSTM and the
    // sequence branch are skipped entirely).
    const Var dpre = dzs.valid() ? matmul(t, w.merge_W, concat_rows(t, dzs, dzp))
                                 : matmul(t, slice_cols(t, w.merge_W, D, D), dzp);
    out.da = matmul(t, w.out_W, ad::tanh_jvp(t, m, dpre, kDirs));
  }
  if (spec.physics) apply_physics_head(t, spec, xp, B, out);
  return out;
}

template <class S>
Var record_head(ad::Tape<S>& t, const WeightVars<S>& w, Var h_last, Var xp) {
  return head_vars(t, w, h_last, xp).a;
}

template <class S>
void copy_gradients(ad::Tape<S>& t, const WeightVars<S>& w, NetWeights* grad) {
  auto get = [&t](Var v) { return t.grad(v).template cast<double>(); };
  grad->lstm.resize(w.lstm.size());
  for (std::size_t l = 0; l < w.lstm.size(); ++l) {
    grad->lstm[l].W_ih = get(w.lstm[l].W_ih);
    grad->lstm[l].W_hh = get(w.lstm[l].W_hh);
    grad->lstm[l].b = get(w.lstm[l].b);
  }
  grad->seq_W = get(w.seq_W);
  grad->seq_b = get(w.seq_b);
  grad->phy_W = get(w.phy_W);
  grad->phy_b = get(w.phy_b);
  grad->merge_W = get(w.merge_W);
  grad->merge_b = get(w.merge_b);
  grad->out_W = get(w.out_W);
  grad->out_b = get(w.out_b);
}

#define RACER_NET_INSTANTIATE(S)                                                                                 \
  template WeightVars<S> record_weights<S>(ad::Tape<S>&, const NetWeights&, bool);                               \
  template Outputs<S> record_net<S>(ad::Tape<S>&, const NetSpec&, const WeightVars<S>&, const NetBatch&, Tangent); \
  template Outputs<S> record_net_on<S>(ad::Tape<S>&, const NetSpec&, const WeightVars<S>&, Var, Var, int, Tangent); \
  template Var record_head<S>(ad::Tape<S>&, const WeightVars<S>&, Var, Var);                                  \
  template void copy_gradients<S>(ad::Tape<S>&, const WeightVars<S>&, NetWeights*);
RACER_NET_INSTANTIATE(float)
RACER_NET_INSTANTIATE(double)
#undef RACER_NET_INSTANTIATE

}  // namespace racer::net_graph
