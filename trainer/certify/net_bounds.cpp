#include "certify/net_bounds.h"

#include <algorithm>

#include <cfloat>
#include <cmath>
#include <vector>

#include "certify/physics_head_bounds.h"
#include "certify/sym_interval.h"

namespace racer {
namespace {

using iv::Interval;
using iv::inverse;

// The state directions of net/net_graph.cpp on the window features [s, v, vl, r] and on X_phy (v, s, r).
constexpr double kSeqDir[3][NetSpec::kSeqFeatures] = {{0, 1, 1, 0}, {1, 0, 0, 0}, {0, 0, 1, 1}};

// The window features [s, v, vl = v + r, r] of a box of states, in physical units.
std::array<Interval, 4> level_features(const StateBox& b) {
  const Interval s{b.lo[0], b.hi[0]}, v{b.lo[1], b.hi[1]}, r{b.lo[2], b.hi[2]};
  return {s, v, iv::add(v, r), r};
}

// The window features of a box of states, z-scored.
std::array<Interval, 4> seq_features(const NetSpec& spec, const StateBox& b) {
  std::array<Interval, 4> f = level_features(b);
  for (std::size_t k = 0; k < 4; ++k) f[k] = iv::zscore(f[k], spec.seq_mean[k], spec.seq_std[k]);
  return f;
}

// The change features [ds, dv, dvl, dr] from any state of `prev` to any state of `cur`, z-scored
// with the increment statistics: what a change-reading LSTM (NetSpec.seq_increments) reads.
std::array<Interval, 4> change_features(const NetSpec& spec, const StateBox& prev, const StateBox& cur) {
  const auto p = level_features(prev), c = level_features(cur);
  std::array<Interval, 4> out;
  for (std::size_t k = 0; k < 4; ++k) {
    const Interval d = iv::add(c[k], Interval{-p[k].hi, -p[k].lo});  // negation is exact
    out[k] = iv::zscore(d, spec.inc_mean[k], spec.inc_std[k]);
  }
  return out;
}

// Row `row` of a kBox history as affine forms in its own three symbols (s, v, r of that row, at
// columns 3 row .. 3 row + 2 of m): the z-scored features [s, v, vl = v + r, r].
iv::SymVec history_row_symbolic(const NetSpec& spec, const StateBox& b, int row, Eigen::Index m) {
  iv::SymVec x{Eigen::VectorXd::Zero(4), Eigen::MatrixXd::Zero(4, m), Eigen::VectorXd::Zero(4)};
  double mid[3], rad[3];
  for (std::size_t k = 0; k < 3; ++k) {
    mid[k] = 0.5 * (b.lo[k] + b.hi[k]);
    rad[k] = std::max(b.hi[k] - mid[k], mid[k] - b.lo[k]) * (1 + 2 * DBL_EPSILON);
  }
  const Eigen::Index col = 3 * row;
  // feature f = (sum of coordinates - mean) / std; coordinates: s -> s, v -> v, vl -> v + r, r -> r.
  const int uses[4][2] = {{0, -1}, {1, -1}, {1, 2}, {2, -1}};
  for (int f = 0; f < 4; ++f) {
    const auto fi = static_cast<std::size_t>(f);
    double centre = 0;
    for (int q : uses[f])
      if (q >= 0) {
        centre += mid[q];
        x.G(f, col + q) = rad[q] / spec.seq_std[fi];
      }
    x.c(f) = (centre - spec.seq_mean[fi]) / spec.seq_std[fi];
    // A few roundings per entry: 4 ulp of each magnitude, with margin.
    x.e(f) = 16 * DBL_EPSILON * (std::fabs(x.c(f)) + std::fabs(spec.seq_mean[fi] / spec.seq_std[fi]) +
                                 x.G.row(f).cwiseAbs().sum()) +
             1e-300;
  }
  return x;
}

void set(iv::IMat& m, Eigen::Index row, Eigen::Index col, Interval x) {
  m.lo(row, col) = x.lo;
  m.hi(row, col) = x.hi;
}

}  // namespace

NetBounder::NetBounder(const NetSpec& spec, const NetWeights& weights, HistoryClaim claim, const StateBox& history_box)
    : spec_(spec),
      weights_(weights),
      claim_(claim),
      history_box_(history_box),
      hidden_(spec.hidden),
      dense_(spec.dense),
      merge_(spec.merge) {
  const std::size_t layers = weights_.lstm.size();
  for (const auto& l : weights_.lstm) abs_W_ih_.push_back(l.W_ih.cwiseAbs());
  abs_seq_W_ = weights_.seq_W.cwiseAbs();
  abs_phy_W_ = weights_.phy_W.cwiseAbs();
  abs_merge_W_ = weights_.merge_W.cwiseAbs();
  abs_out_W_ = weights_.out_W.cwiseAbs();
  const auto H = static_cast<std::size_t>(hidden_);

  // History: interval LSTM steps from h = c = 0, every layer-0 input either unbounded (kAny) or a
  // row of the box (kBox), each step intersected with the generic bounds |h| <= 1, |c_t| <= t.
  // (None for a streaming net: its state is bounded by |h| <= 1 alone, below.)
  const int steps = spec_.streaming ? 0 : spec_.seq_sees_current ? spec_.seq_len - 1 : spec_.seq_len;
  std::vector<Interval> x0(NetSpec::kSeqFeatures, Interval{-INFINITY, INFINITY});
  if (claim == HistoryClaim::kBox) {
    // A change-reading LSTM reads, at every history step, the change between two rows of the box.
    const auto f =
        spec_.seq_increments ? change_features(spec_, history_box, history_box) : seq_features(spec_, history_box);
    x0.assign(f.begin(), f.end());
  }
  std::vector<std::vector<Interval>> h(layers, std::vector<Interval>(H, Interval{0, 0})), c = h;
  std::vector<Eigen::MatrixXd> w_ih_hh;
  for (const auto& l : weights_.lstm) {
    Eigen::MatrixXd w_stacked(4 * hidden_, l.W_ih.cols() + hidden_);
    w_stacked << l.W_ih, l.W_hh;
    w_ih_hh.push_back(std::move(w_stacked));
  }
  // kBox also carries symbolic intervals (sym_interval.h) in the history rows' coordinates: each
  // step both enclosures are computed and each is tightened by the other, entry by entry.
  // (Level rows only: the symbols are a row's own s, v, r, which a change of rows does not have.)
  const bool symbolic = claim == HistoryClaim::kBox && steps > 0 && !spec_.seq_increments;
  Eigen::Index m = 3 * static_cast<Eigen::Index>(std::max(steps, 0));  // symbols so far
  std::vector<iv::SymVec> hs(layers), cs(layers);
  if (symbolic)
    for (std::size_t l = 0; l < layers; ++l) {
      hs[l] = {Eigen::VectorXd::Zero(hidden_), Eigen::MatrixXd::Zero(hidden_, m), Eigen::VectorXd::Zero(hidden_)};
      cs[l] = hs[l];
    }
  auto both = [](std::vector<Interval>& in, iv::SymVec& sym) {
    for (std::size_t k = 0; k < in.size(); ++k) {
      const auto kk = static_cast<Eigen::Index>(k);
      // Both enclose the same set; an empty intersection would be a bug, and then the plain
      // interval (the simpler enclosure) is kept rather than anything unsound.
      const Interval both_ways = iv::intersect(in[k], sym.concretize(kk));
      if (both_ways.lo <= both_ways.hi) in[k] = both_ways;
      sym.tighten(kk, in[k]);
    }
  };
  std::vector<Interval> layer_in, gate_pre(4 * H), c_next(H), h_next(H);
  for (int t = 1; t <= steps; ++t) {
    const Interval cbound{-static_cast<double>(t), static_cast<double>(t)};
    std::vector<Interval> input = x0;
    iv::SymVec sym_in;
    if (symbolic) sym_in = history_row_symbolic(spec_, history_box, t - 1, 3 * steps);
    for (std::size_t l = 0; l < layers; ++l) {
      layer_in = input;
      layer_in.insert(layer_in.end(), h[l].begin(), h[l].end());
      iv::matvec(w_ih_hh[l], layer_in.data(), &weights_.lstm[l].b, gate_pre.data());
      iv::SymVec zs, gi, gf, gg, go;
      if (symbolic) {
        sym_in.pad(m);
        hs[l].pad(m);
        zs = iv::sym_linear(w_ih_hh[l], iv::sym_stack(sym_in, hs[l]), weights_.lstm[l].b);
        both(gate_pre, zs);
        gi = iv::sym_activation(iv::sym_rows(zs, 0, hidden_), iv::Activation::kSigmoid);
        gf = iv::sym_activation(iv::sym_rows(zs, hidden_, hidden_), iv::Activation::kSigmoid);
        gg = iv::sym_activation(iv::sym_rows(zs, 2 * hidden_, hidden_), iv::Activation::kTanh);
        go = iv::sym_activation(iv::sym_rows(zs, 3 * hidden_, hidden_), iv::Activation::kSigmoid);
      }
      for (std::size_t k = 0; k < H; ++k) {
        const Interval i = iv::sigmoid(gate_pre[k]), f = iv::sigmoid(gate_pre[H + k]),
                       g = iv::tanh(gate_pre[2 * H + k]);
        c_next[k] = iv::intersect(iv::add(iv::mul(f, c[l][k]), iv::mul(i, g)), cbound);
      }
      if (symbolic) {
        cs[l].pad(m);
        cs[l] = iv::sym_add(iv::sym_mul(gf, cs[l]), iv::sym_mul(gi, gg));
        both(c_next, cs[l]);
        m = cs[l].consolidate(m);
      }
      for (std::size_t k = 0; k < H; ++k) {
        const Interval o = iv::sigmoid(gate_pre[3 * H + k]);
        h_next[k] = iv::intersect(iv::mul(o, iv::tanh(c_next[k])), Interval{-1, 1});
      }
      if (symbolic) {
        go.pad(m);
        hs[l] = iv::sym_mul(go, iv::sym_activation(cs[l], iv::Activation::kTanh));
        both(h_next, hs[l]);
        m = hs[l].consolidate(m);
        sym_in = hs[l];
      }
      c[l] = c_next;
      h[l] = h_next;
      input = h[l];
    }
  }

  if (spec_.seq_sees_current) {
    // What the current step adds to its gates from the history (W_hh h_prev + b), and c_prev.
    history_gate_pre_.resize(layers);
    prev_cell_.resize(layers);
    iv::IMat h_prev;
    for (std::size_t l = 0; l < layers; ++l) {
      h_prev.resize(hidden_, 1);
      prev_cell_[l].resize(hidden_, 1);
      for (std::size_t k = 0; k < H; ++k) {
        set(h_prev, static_cast<Eigen::Index>(k), 0, h[l][k]);
        set(prev_cell_[l], static_cast<Eigen::Index>(k), 0, c[l][k]);
      }
      interval_matmul_(weights_.lstm[l].W_hh, weights_.lstm[l].W_hh.cwiseAbs(), h_prev, &weights_.lstm[l].b,
                       history_gate_pre_[l]);
    }
    layer_inputs_.resize(layers + 1);
    layer_inputs_[0].resize(NetSpec::kSeqFeatures, 4);
    for (int j = 0; j < 3; ++j)
      for (int f = 0; f < NetSpec::kSeqFeatures; ++f) {
        const Interval inv = inverse(spec_.lstm_in_std()[static_cast<std::size_t>(f)]);
        set(layer_inputs_[0], f, 1 + j, kSeqDir[j][f] == 0 ? Interval{0, 0} : inv);
      }
    for (std::size_t l = 1; l <= layers; ++l) layer_inputs_[l].resize(hidden_, 4);
  } else {
    // Past-only: the sequence branch never sees the current state; its output is one interval.
    // A streaming net's carried state has read an unbounded stream (its c has no bound), so for
    // it, under either claim, the last layer's h is anything in [-1, 1]^H (h = o tanh(c)).
    iv::IMat h_last, seq_pre;
    h_last.resize(hidden_, 1);
    for (std::size_t k = 0; k < H; ++k) {
      set(h_last, static_cast<Eigen::Index>(k), 0, spec_.streaming ? Interval{-1, 1} : h[layers - 1][k]);
    }
    interval_matmul_(weights_.seq_W, abs_seq_W_, h_last, &weights_.seq_b, seq_pre);
    past_only_seq_out_.resize(dense_, 1);
    iv::tanh(seq_pre.lo.col(0), seq_pre.hi.col(0), past_only_seq_out_.lo.col(0), past_only_seq_out_.hi.col(0));
  }

  // X_phy seeds: direction j moves feature j of (v, s, r) by 1 / std_j.
  iv::IMat seeds;
  seeds.resize(NetSpec::kPhyFeatures, 3);
  seeds.set_zero();
  for (int j = 0; j < 3; ++j) set(seeds, j, j, inverse(spec_.phy_std[static_cast<std::size_t>(j)]));
  interval_matmul_(weights_.phy_W, abs_phy_W_, seeds, nullptr, phy_pre_tangents_);

  gate_pre_.resize(4 * hidden_, 4);
  gates_.resize(4 * hidden_, 1);
  gate_slopes_.resize(4 * hidden_, 1);
  gate_tangents_.resize(4 * hidden_, 3);
  cell_.resize(hidden_, 1);
  cell_tangents_.resize(hidden_, 3);
  tanh_cell_.resize(hidden_, 1);
  tanh_cell_slopes_.resize(hidden_, 1);
  product_sum_.resize(hidden_, 1);
  dense_slopes_.resize(dense_, 1);
  product_term_.resize(hidden_, 1);
  phy_input_.resize(NetSpec::kPhyFeatures, 1);
  merge_input_.resize(2 * dense_, 7);
  merge_out_.resize(merge_, 7);
  merge_slopes_.resize(merge_, 1);
}

void NetBounder::lstm_current_step(std::size_t layer) {
  const Eigen::Index H = hidden_;
  const auto L = static_cast<double>(spec_.seq_len);
  interval_matmul_(weights_.lstm[layer].W_ih, abs_W_ih_[layer], layer_inputs_[layer], nullptr, gate_pre_);
  iv::add(gate_pre_.lo.col(0), gate_pre_.hi.col(0), history_gate_pre_[layer].lo.col(0),
          history_gate_pre_[layer].hi.col(0), gate_pre_.lo.col(0), gate_pre_.hi.col(0));
  // Gates i, f, g, o and their derivatives at the gate inputs.
  for (int blk = 0; blk < 4; ++blk) {
    auto zl = gate_pre_.lo.col(0).segment(blk * H, H), zh = gate_pre_.hi.col(0).segment(blk * H, H);
    auto gl = gates_.lo.col(0).segment(blk * H, H), gh = gates_.hi.col(0).segment(blk * H, H);
    auto dl = gate_slopes_.lo.col(0).segment(blk * H, H), dh = gate_slopes_.hi.col(0).segment(blk * H, H);
    if (blk == 2) {
      iv::tanh(zl, zh, gl, gh);
      iv::dtanh(zl, zh, dl, dh);
    } else {
      iv::sigmoid(zl, zh, gl, gh);
      iv::dsigmoid(zl, zh, dl, dh);
    }
  }
  for (int j = 0; j < 3; ++j)
    iv::mul(gate_slopes_.lo.col(0), gate_slopes_.hi.col(0), gate_pre_.lo.col(1 + j), gate_pre_.hi.col(1 + j),
            gate_tangents_.lo.col(j), gate_tangents_.hi.col(j));
  auto seg_lo = [H](iv::IMat& m, int col, int blk) { return m.lo.col(col).segment(blk * H, H); };
  auto seg_hi = [H](iv::IMat& m, int col, int blk) { return m.hi.col(col).segment(blk * H, H); };
  auto sum_lo = product_sum_.lo.col(0).head(H), sum_hi = product_sum_.hi.col(0).head(H);
  auto term_lo = product_term_.lo.col(0), term_hi = product_term_.hi.col(0);
  const auto prev_cell_lo = prev_cell_[layer].lo.col(0), prev_cell_hi = prev_cell_[layer].hi.col(0);
  // c = f c_prev + i g, and |c| <= L after L steps.
  iv::mul(seg_lo(gates_, 0, 1), seg_hi(gates_, 0, 1), prev_cell_lo, prev_cell_hi, sum_lo, sum_hi);
  iv::mul(seg_lo(gates_, 0, 0), seg_hi(gates_, 0, 0), seg_lo(gates_, 0, 2), seg_hi(gates_, 0, 2), term_lo, term_hi);
  iv::add(sum_lo, sum_hi, term_lo, term_hi, cell_.lo.col(0), cell_.hi.col(0));
  cell_.lo = cell_.lo.cwiseMax(-L);
  cell_.hi = cell_.hi.cwiseMin(L);
  // dc = df c_prev + di g + i dg (c_prev carries no tangent).
  for (int j = 0; j < 3; ++j) {
    iv::mul(seg_lo(gate_tangents_, j, 1), seg_hi(gate_tangents_, j, 1), prev_cell_lo, prev_cell_hi, sum_lo, sum_hi);
    iv::mul(seg_lo(gate_tangents_, j, 0), seg_hi(gate_tangents_, j, 0), seg_lo(gates_, 0, 2), seg_hi(gates_, 0, 2),
            term_lo, term_hi);
    iv::add(sum_lo, sum_hi, term_lo, term_hi, sum_lo, sum_hi);
    iv::mul(seg_lo(gates_, 0, 0), seg_hi(gates_, 0, 0), seg_lo(gate_tangents_, j, 2), seg_hi(gate_tangents_, j, 2),
            term_lo, term_hi);
    iv::add(sum_lo, sum_hi, term_lo, term_hi, cell_tangents_.lo.col(j), cell_tangents_.hi.col(j));
  }
  iv::tanh(cell_.lo.col(0), cell_.hi.col(0), tanh_cell_.lo.col(0), tanh_cell_.hi.col(0));
  iv::dtanh(cell_.lo.col(0), cell_.hi.col(0), tanh_cell_slopes_.lo.col(0), tanh_cell_slopes_.hi.col(0));
  // h = o tanh(c); dh = do tanh(c) + o tanh'(c) dc.
  iv::IMat& X = layer_inputs_[layer + 1];
  iv::mul(seg_lo(gates_, 0, 3), seg_hi(gates_, 0, 3), tanh_cell_.lo.col(0), tanh_cell_.hi.col(0), X.lo.col(0),
          X.hi.col(0));
  X.lo.col(0) = X.lo.col(0).cwiseMax(-1.0);
  X.hi.col(0) = X.hi.col(0).cwiseMin(1.0);
  for (int j = 0; j < 3; ++j) {
    iv::mul(seg_lo(gate_tangents_, j, 3), seg_hi(gate_tangents_, j, 3), tanh_cell_.lo.col(0), tanh_cell_.hi.col(0),
            sum_lo, sum_hi);
    iv::mul(tanh_cell_slopes_.lo.col(0), tanh_cell_slopes_.hi.col(0), cell_tangents_.lo.col(j),
            cell_tangents_.hi.col(j), term_lo, term_hi);
    iv::mul(seg_lo(gates_, 0, 3), seg_hi(gates_, 0, 3), term_lo, term_hi, term_lo, term_hi);
    iv::add(sum_lo, sum_hi, term_lo, term_hi, X.lo.col(1 + j), X.hi.col(1 + j));
  }
}

NetDerivativeBounds NetBounder::bounds(const StateBox& b) {
  const Eigen::Index D = dense_;
  // Physical branch: X_phy = (v, s, r) z-scored; constant tangents phy_pre_tangents_ through tanh.
  const Interval s{b.lo[0], b.hi[0]}, v{b.lo[1], b.hi[1]}, r{b.lo[2], b.hi[2]};
  set(phy_input_, 0, 0, iv::zscore(v, spec_.phy_mean[0], spec_.phy_std[0]));
  set(phy_input_, 1, 0, iv::zscore(s, spec_.phy_mean[1], spec_.phy_std[1]));
  set(phy_input_, 2, 0, iv::zscore(r, spec_.phy_mean[2], spec_.phy_std[2]));
  interval_matmul_(weights_.phy_W, abs_phy_W_, phy_input_, &weights_.phy_b, phy_dense_pre_);
  iv::tanh(phy_dense_pre_.lo.col(0), phy_dense_pre_.hi.col(0), merge_input_.lo.col(0).tail(D),
           merge_input_.hi.col(0).tail(D));
  auto slope_lo = dense_slopes_.lo.col(0), slope_hi = dense_slopes_.hi.col(0);
  iv::dtanh(phy_dense_pre_.lo.col(0), phy_dense_pre_.hi.col(0), slope_lo, slope_hi);
  for (int j = 0; j < 3; ++j) {
    iv::mul(slope_lo, slope_hi, phy_pre_tangents_.lo.col(j), phy_pre_tangents_.hi.col(j),
            merge_input_.lo.col(1 + j).tail(D), merge_input_.hi.col(1 + j).tail(D));
    merge_input_.lo.col(4 + j).tail(D) = merge_input_.lo.col(1 + j).tail(D);
    merge_input_.hi.col(4 + j).tail(D) = merge_input_.hi.col(1 + j).tail(D);
  }
  // The phy derivative holds the sequence branch fixed.
  merge_input_.lo.block(0, 4, D, 3).setZero();
  merge_input_.hi.block(0, 4, D, 3).setZero();

  if (spec_.seq_sees_current) {
    // The current step reads the current row (levels), or the change into it from the previous
    // row: unbounded under any history, from a row of the history box under kBox.
    std::array<Interval, 4> f;
    if (!spec_.seq_increments) {
      f = seq_features(spec_, b);
    } else if (claim_ == HistoryClaim::kBox) {
      f = change_features(spec_, history_box_, b);
    } else {
      f.fill(Interval{-INFINITY, INFINITY});
    }
    for (int k = 0; k < NetSpec::kSeqFeatures; ++k) set(layer_inputs_[0], k, 0, f[static_cast<std::size_t>(k)]);
    for (std::size_t l = 0; l < weights_.lstm.size(); ++l) lstm_current_step(l);
    interval_matmul_(weights_.seq_W, abs_seq_W_, layer_inputs_.back(), &weights_.seq_b, seq_dense_pre_);
    iv::tanh(seq_dense_pre_.lo.col(0), seq_dense_pre_.hi.col(0), merge_input_.lo.col(0).head(D),
             merge_input_.hi.col(0).head(D));
    iv::dtanh(seq_dense_pre_.lo.col(0), seq_dense_pre_.hi.col(0), slope_lo, slope_hi);
    for (int j = 0; j < 3; ++j)
      iv::mul(slope_lo, slope_hi, seq_dense_pre_.lo.col(1 + j), seq_dense_pre_.hi.col(1 + j),
              merge_input_.lo.col(1 + j).head(D), merge_input_.hi.col(1 + j).head(D));
  } else {
    merge_input_.lo.col(0).head(D) = past_only_seq_out_.lo.col(0);
    merge_input_.hi.col(0).head(D) = past_only_seq_out_.hi.col(0);
    merge_input_.lo.block(0, 1, D, 3).setZero();
    merge_input_.hi.block(0, 1, D, 3).setZero();
  }

  // Merge and output: columns 0 value, 1-3 total tangents, 4-6 phy tangents.
  interval_matmul_(weights_.merge_W, abs_merge_W_, merge_input_, &weights_.merge_b, merge_pre_);
  iv::tanh(merge_pre_.lo.col(0), merge_pre_.hi.col(0), merge_out_.lo.col(0), merge_out_.hi.col(0));
  iv::dtanh(merge_pre_.lo.col(0), merge_pre_.hi.col(0), merge_slopes_.lo.col(0), merge_slopes_.hi.col(0));
  for (int k = 1; k < 7; ++k)
    iv::mul(merge_slopes_.lo.col(0), merge_slopes_.hi.col(0), merge_pre_.lo.col(k), merge_pre_.hi.col(k),
            merge_out_.lo.col(k), merge_out_.hi.col(k));
  interval_matmul_(weights_.out_W, abs_out_W_, merge_out_, &weights_.out_b, output_);

  NetDerivativeBounds res;
  res.a = {output_.lo(0, 0), output_.hi(0, 0)};
  for (int j = 0; j < 3; ++j) {
    res.d[kTotalDerivative][static_cast<std::size_t>(j)] = {output_.lo(0, 1 + j), output_.hi(0, 1 + j)};
    res.d[kPhyDerivative][static_cast<std::size_t>(j)] = {output_.lo(0, 4 + j), output_.hi(0, 4 + j)};
  }
  if (spec_.physics) bound_physics_head(*spec_.physics, b, res);  // racer-phys: the output is a correction
  return res;
}

}  // namespace racer
