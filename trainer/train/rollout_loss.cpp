// Rollout training: the closed loop recorded on the autodiff tape (see rollout_loss.h).
#include "train/rollout_loss.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "autodiff/ops.h"
#include "net/net_graph.h"
#include "common/rng.h"

namespace racer {
namespace {

using ad::Var;

// Its own tape per thread and scalar: a rollout's graph (K model calls) is far larger than a
// one-step batch's, and sharing net_loss's tape would make each reallocate the other's nodes.
template <class S>
ad::Tape<S>& rollout_tape() {
  thread_local ad::Tape<S> tape;
  tape.clear();
  return tape;
}

void check_starts(const NetSpec& spec, const RolloutSet& set, std::span<const std::size_t> starts, int K) {
  const int h = spec.history_length();
  if (K < 1) throw std::invalid_argument("rollout: K must be >= 1");
  if (starts.empty()) throw std::invalid_argument("rollout: no start rows");
  if (set.v.size() != set.size() || set.vl.size() != set.size()) throw std::invalid_argument("rollout: s, v, vl sizes differ");
  if (!set.fits(h, K)) throw std::invalid_argument("rollout: the set is too short for the window plus K steps");
  for (const std::size_t i0 : starts) {
    if (!set.valid_start(i0, h, K)) {
      throw std::invalid_argument("rollout: start row " + std::to_string(i0) + " leaves no room for the window (" +
                                  std::to_string(h) + " rows) and " + std::to_string(K) + " steps");
    }
  }
}

template <class S>
struct RecordedRollout {
  Var spacing_mse;
  std::vector<Var> s, v;  // 1 x B after each step
};

// One step of the paper's explicit Euler on the tape, as integrate_step(kPaperEuler, clamp_v =
// true): spacing moves with the old speeds, the new speed is clamped at 0; the step is recorded.
template <class S>
void euler_step(ad::Tape<S>& t, double dt, Var a, Var vl, Var& s, Var& v, RecordedRollout<S>& rec) {
  const Var s_next = lincomb(t, s, S(1), sub(t, vl, v), static_cast<S>(dt));
  v = relu(t, lincomb(t, v, S(1), a, static_cast<S>(dt)));
  s = s_next;
  rec.s.push_back(s);
  rec.v.push_back(v);
}

// rec.spacing_mse: the spacing errors after steps 1..K against the true states, all starts at once.
template <class S>
void score_spacing(ad::Tape<S>& t, const RolloutSet& set, std::span<const std::size_t> starts, int K,
                   RecordedRollout<S>& rec) {
  const int B = static_cast<int>(starts.size());
  Var s_true;
  auto& St = t.leaf_in_place(1, K * B, false, &s_true);
  for (int k = 0; k < K; ++k)
    for (int b = 0; b < B; ++b)
      St(0, k * B + b) = static_cast<S>(set.s[starts[static_cast<std::size_t>(b)] + static_cast<std::size_t>(k + 1)]);
  const Var s_all = K == 1 ? rec.s[0] : concat_cols(t, rec.s);
  rec.spacing_mse = mean(t, square(t, sub(t, s_all, s_true)));
}

template <class S>
RecordedRollout<S> record_rollout(ad::Tape<S>& t, const NetSpec& spec, const net_graph::WeightVars<S>& wv,
                                  const RolloutSet& set, std::span<const std::size_t> starts, int K) {
  const int B = static_cast<int>(starts.size());
  const int h = spec.history_length(), L = spec.seq_len;
  const double dt = set.dt;
  // A 1 x B constant from a per-row series, at offset `k` from every start.
  auto row_leaf = [&](const std::vector<double>& x, std::ptrdiff_t k) {
    Var out;
    auto& m = t.leaf_in_place(1, B, false, &out);
    for (int b = 0; b < B; ++b)
      m(0, b) = static_cast<S>(x[static_cast<std::size_t>(static_cast<std::ptrdiff_t>(starts[static_cast<std::size_t>(b)]) + k)]);
    return out;
  };
  auto z = [&](Var x, double mean, double sd) { return affine(t, x, static_cast<S>(1.0 / sd), static_cast<S>(-mean / sd)); };
  // One LSTM input row, z-scored, as a 4 x B block: the features [s, v, vl, r] of a window row
  // (levels), or of the change from one window row to the next (seq_increments).
  struct Raw {
    Var s, v, vl;
  };
  auto lstm_row = [&](const Raw& prev, const Raw& cur) {
    Var f[4];
    if (spec.seq_increments) {
      f[0] = sub(t, cur.s, prev.s);
      f[1] = sub(t, cur.v, prev.v);
      f[2] = sub(t, cur.vl, prev.vl);
      f[3] = sub(t, f[2], f[1]);  // the change of r = vl - v
    } else {
      f[0] = cur.s, f[1] = cur.v, f[2] = cur.vl, f[3] = sub(t, cur.vl, cur.v);
    }
    for (std::size_t k = 0; k < 4; ++k) f[k] = z(f[k], spec.lstm_in_mean()[k], spec.lstm_in_std()[k]);
    return concat_rows(t, concat_rows(t, concat_rows(t, f[0], f[1]), f[2]), f[3]);
  };
  // raw[j] is the window row of time i0 - h + 1 + j: first the true history, then the simulation.
  // rows[j] is what LSTM step j reads: window row j (levels) or the change j -> j + 1.
  std::vector<Raw> raw;
  std::vector<Var> rows;
  raw.reserve(static_cast<std::size_t>(h + K));
  rows.reserve(static_cast<std::size_t>(h + K));
  auto push_row = [&](Var s, Var v, Var vl) {
    raw.push_back({s, v, vl});
    if (!spec.seq_increments) rows.push_back(lstm_row(raw.back(), raw.back()));
    else if (raw.size() >= 2) rows.push_back(lstm_row(raw[raw.size() - 2], raw.back()));
  };
  for (int j = 0; j < h; ++j) {
    const std::ptrdiff_t k = j - h + 1;
    push_row(row_leaf(set.s, k), row_leaf(set.v, k), row_leaf(set.vl, k));
  }
  RecordedRollout<S> rec;
  Var s = row_leaf(set.s, 0), v = row_leaf(set.v, 0);
  Var vl = row_leaf(set.vl, 0);
  std::vector<Var> lstm_in;
  for (int k = 0; k < K; ++k) {
    // The LSTM reads the first L rows of the window (all of it, or all but the current row when
    // it is past-only), or the first L changes (all of an L + 1 row window; all but the change into
    // the current row when past-only), as net_graph::record_net does.
    lstm_in.assign(rows.begin() + k, rows.begin() + k + L);
    const Var x0 = L == 1 ? lstm_in[0] : concat_cols(t, lstm_in);
    const Var xp = concat_rows(t, concat_rows(t, z(v, spec.phy_mean[0], spec.phy_std[0]), z(s, spec.phy_mean[1], spec.phy_std[1])),
                               z(sub(t, vl, v), spec.phy_mean[2], spec.phy_std[2]));
    const Var a = net_graph::record_net_on(t, spec, wv, x0, xp, B, net_graph::Tangent::kNone).a;
    euler_step(t, dt, a, vl, s, v, rec);
    vl = row_leaf(set.vl, k + 1);
    push_row(s, v, vl);
  }
  score_spacing(t, set, starts, K, rec);
  return rec;
}

// ---------------------------------------------------------------------------------------------
// Streaming networks: the LSTM state is carried, one step per row.

// Every layer's (h, c), H x B each.
struct StreamState {
  std::vector<Var> h, c;
};

template <class S>
Var z_scored(ad::Tape<S>& t, Var x, double mean, double sd) {
  return affine(t, x, static_cast<S>(1.0 / sd), static_cast<S>(-mean / sd));
}

// The LSTM's z-scored level features [s, v, vl, r] (4 x B) of 1 x B rows s, v, vl.
template <class S>
Var stream_features(ad::Tape<S>& t, const NetSpec& spec, Var s, Var v, Var vl) {
  const Var f[4] = {z_scored(t, s, spec.seq_mean[0], spec.seq_std[0]), z_scored(t, v, spec.seq_mean[1], spec.seq_std[1]),
                    z_scored(t, vl, spec.seq_mean[2], spec.seq_std[2]),
                    z_scored(t, sub(t, vl, v), spec.seq_mean[3], spec.seq_std[3])};
  return concat_rows(t, concat_rows(t, concat_rows(t, f[0], f[1]), f[2]), f[3]);
}

// The z-scored X_phy (v, s, r) (3 x B).
template <class S>
Var stream_phy(ad::Tape<S>& t, const NetSpec& spec, Var s, Var v, Var vl) {
  return concat_rows(t, concat_rows(t, z_scored(t, v, spec.phy_mean[0], spec.phy_std[0]), z_scored(t, s, spec.phy_mean[1], spec.phy_std[1])),
                     z_scored(t, sub(t, vl, v), spec.phy_mean[2], spec.phy_std[2]));
}

// A 4 x (steps B) block of the TRUE rows' LSTM features, column block j = row start + j of every
// stream (starts offset by `first`), read straight from the set.
template <class S>
Var true_features(ad::Tape<S>& t, const NetSpec& spec, const RolloutSet& set, std::span<const std::size_t> starts,
                  std::ptrdiff_t first, int steps) {
  const int B = static_cast<int>(starts.size());
  Var x;
  auto& X = t.leaf_in_place(NetSpec::kSeqFeatures, steps * B, false, &x);
  for (int j = 0; j < steps; ++j)
    for (int b = 0; b < B; ++b) {
      const auto row = static_cast<std::size_t>(static_cast<std::ptrdiff_t>(starts[static_cast<std::size_t>(b)]) + first + j);
      const double f[4] = {set.s[row], set.v[row], set.vl[row], set.vl[row] - set.v[row]};
      for (int k = 0; k < 4; ++k)
        X(k, j * B + b) = static_cast<S>((f[k] - spec.seq_mean[static_cast<std::size_t>(k)]) / spec.seq_std[static_cast<std::size_t>(k)]);
    }
  return x;
}

// The stacked LSTM from a zero state over `steps` input steps (x: 4 x steps B, block j = step j),
// with the fused layer op. Returns the last layer's h of every step (H x steps B) and, in `state`,
// every layer's (h, c) after the last step.
template <class S>
Var stream_lstm(ad::Tape<S>& t, const NetSpec& spec, const net_graph::WeightVars<S>& wv, Var x, int B, int steps,
                StreamState* state) {
  const int H = spec.hidden;
  Var x_all = x;
  for (std::size_t l = 0; l < wv.lstm.size(); ++l) {
    const auto& lw = wv.lstm[l];
    const Var zx = add_bias(t, matmul(t, lw.W_ih, x_all), lw.b);
    const Var hc = ad::lstm_layer(t, zx, lw.W_hh, B, steps);
    x_all = slice_rows(t, hc, 0, H);
    if (state) {
      state->h.push_back(steps == 1 ? x_all : slice_cols(t, x_all, (steps - 1) * B, B));
      const Var c_all = slice_rows(t, hc, H, H);
      state->c.push_back(steps == 1 ? c_all : slice_cols(t, c_all, (steps - 1) * B, B));
    }
  }
  return x_all;
}

// One LSTM step of every layer on input features x (4 x B), in place on `state`.
template <class S>
void stream_step(ad::Tape<S>& t, const NetSpec& spec, const net_graph::WeightVars<S>& wv, Var x, StreamState& state) {
  const int H = spec.hidden;
  for (std::size_t l = 0; l < wv.lstm.size(); ++l) {
    const auto& lw = wv.lstm[l];
    const Var z = add(t, add_bias(t, matmul(t, lw.W_ih, x), lw.b), matmul(t, lw.W_hh, state.h[l]));
    const Var hc = ad::lstm_cell(t, z, state.c[l]);
    state.h[l] = slice_rows(t, hc, 0, H);
    state.c[l] = slice_rows(t, hc, H, H);
    x = state.h[l];
  }
}

// The closed-loop rollout of a streaming network: the evaluator's protocol (the state warmed up on
// the true rows i0-L .. i0-1, then carried) with the integrator of record_rollout.
template <class S>
RecordedRollout<S> record_stream_rollout(ad::Tape<S>& t, const NetSpec& spec, const net_graph::WeightVars<S>& wv,
                                         const RolloutSet& set, std::span<const std::size_t> starts, int K) {
  const int B = static_cast<int>(starts.size());
  const int L = spec.seq_len;
  const double dt = set.dt;
  auto row_leaf = [&](const std::vector<double>& x, std::ptrdiff_t k) {
    Var out;
    auto& m = t.leaf_in_place(1, B, false, &out);
    for (int b = 0; b < B; ++b)
      m(0, b) = static_cast<S>(x[static_cast<std::size_t>(static_cast<std::ptrdiff_t>(starts[static_cast<std::size_t>(b)]) + k)]);
    return out;
  };
  StreamState state;
  stream_lstm(t, spec, wv, true_features(t, spec, set, starts, -L, L), B, L, &state);
  RecordedRollout<S> rec;
  Var s = row_leaf(set.s, 0), v = row_leaf(set.v, 0), vl = row_leaf(set.vl, 0);
  for (int k = 0; k < K; ++k) {
    const Var a = net_graph::record_head(t, wv, state.h.back(), stream_phy(t, spec, s, v, vl));
    // The state moves past the current row; the last step's new state would never be read.
    if (k + 1 < K) stream_step(t, spec, wv, stream_features(t, spec, s, v, vl), state);
    euler_step(t, dt, a, vl, s, v, rec);
    vl = row_leaf(set.vl, k + 1);
  }
  score_spacing(t, set, starts, K, rec);
  return rec;
}

// The teacher-forced stream: every input true, so the whole stretch (the warm-up rows and the
// rows before each prediction, L + steps - 1 LSTM steps) runs through the fused layers at once.
template <class S>
StreamTerms stream_impl(const NetSpec& spec, const NetWeights& w, const RolloutSet& set,
                        std::span<const std::size_t> starts, int steps, NetWeights* grad) {
  check_net_weights(spec, w);
  if (!spec.streaming) throw std::invalid_argument("stream_loss: the network does not stream");
  if (steps < 1 || starts.empty()) throw std::invalid_argument("stream_loss: need steps >= 1 and a start row");
  const int L = spec.seq_len, B = static_cast<int>(starts.size());
  if (set.a.size() != set.size()) throw std::invalid_argument("stream_loss: the set has no acceleration targets");
  for (const std::size_t i0 : starts) {
    // The L warm-up rows, the start row and steps - 1 more, all in one stretch.
    if (!set.valid_start(i0, L + 1, steps - 1)) {
      throw std::invalid_argument("stream_loss: start row " + std::to_string(i0) + " leaves no room for the " +
                                  std::to_string(L) + " warm-up rows and " + std::to_string(steps) + " rows");
    }
  }
  auto& t = rollout_tape<S>();
  const auto wv = net_graph::record_weights(t, w, grad != nullptr);
  const Var h_all = stream_lstm(t, spec, wv, true_features(t, spec, set, starts, -L, L + steps - 1), B, L + steps - 1, nullptr);
  // Prediction j (row i0 + j) reads the state after LSTM step L - 1 + j.
  const Var h = slice_cols(t, h_all, (L - 1) * B, steps * B);
  Var xp, y, mask;
  auto& Xp = t.leaf_in_place(NetSpec::kPhyFeatures, steps * B, false, &xp);
  auto& Y = t.leaf_in_place(1, steps * B, false, &y);
  auto& Mk = t.leaf_in_place(1, steps * B, false, &mask);
  std::size_t rows = 0;
  for (int j = 0; j < steps; ++j)
    for (int b = 0; b < B; ++b) {
      const std::size_t row = starts[static_cast<std::size_t>(b)] + static_cast<std::size_t>(j);
      const double f[3] = {set.v[row], set.s[row], set.vl[row] - set.v[row]};
      for (int k = 0; k < 3; ++k)
        Xp(k, j * B + b) = static_cast<S>((f[k] - spec.phy_mean[static_cast<std::size_t>(k)]) / spec.phy_std[static_cast<std::size_t>(k)]);
      const bool scored = std::isfinite(set.a[row]);
      Y(0, j * B + b) = static_cast<S>(scored ? set.a[row] : 0.0);
      Mk(0, j * B + b) = static_cast<S>(scored ? 1.0 : 0.0);
      rows += scored ? 1 : 0;
    }
  if (rows == 0) throw std::invalid_argument("stream_loss: no row of the streams has a target");
  const Var a = net_graph::record_head(t, wv, h, xp);
  const Var mse = affine(t, sum(t, mul(t, square(t, sub(t, a, y)), mask)), static_cast<S>(1.0 / static_cast<double>(rows)), S(0));
  StreamTerms terms;
  terms.mse = static_cast<double>(t.scalar(mse));
  terms.rows = rows;
  if (grad != nullptr) {
    t.backward(mse);
    net_graph::copy_gradients(t, wv, grad);
  }
  return terms;
}

template <class S>
RecordedRollout<S> record_any_rollout(ad::Tape<S>& t, const NetSpec& spec, const net_graph::WeightVars<S>& wv,
                                      const RolloutSet& set, std::span<const std::size_t> starts, int K) {
  return spec.streaming ? record_stream_rollout(t, spec, wv, set, starts, K) : record_rollout(t, spec, wv, set, starts, K);
}

template <class S>
RolloutTerms loss_impl(const NetSpec& spec, const NetWeights& w, const RolloutSet& set,
                       std::span<const std::size_t> starts, int K, NetWeights* grad) {
  check_net_weights(spec, w);
  check_starts(spec, set, starts, K);
  auto& t = rollout_tape<S>();
  const auto wv = net_graph::record_weights(t, w, grad != nullptr);
  const auto rec = record_any_rollout(t, spec, wv, set, starts, K);
  RolloutTerms terms;
  terms.spacing_mse = static_cast<double>(t.scalar(rec.spacing_mse));
  if (grad != nullptr) {
    t.backward(rec.spacing_mse);
    net_graph::copy_gradients(t, wv, grad);
  }
  return terms;
}

}  // namespace

int RolloutConfig::steps_for_epoch(int epoch) const {
  if (!enabled()) return 0;
  long long k = std::max(1, std::min(steps_start, steps));
  for (int e = grow_every; e < epoch && grow_every > 0 && k < steps; e += grow_every) k *= 2;
  return static_cast<int>(std::min<long long>(k, steps));
}

int RolloutConfig::starts_for(int K) const {
  if (K < 1) return 0;
  return std::max(1, std::min(starts, max_window_evals / K));
}

RolloutTerms rollout_loss(const NetSpec& spec, const NetWeights& w, const RolloutSet& set,
                          std::span<const std::size_t> starts, int K, Precision precision, NetWeights* grad) {
  if (precision == Precision::kFloat) return loss_impl<float>(spec, w, set, starts, K, grad);
  return loss_impl<double>(spec, w, set, starts, K, grad);
}

RolloutTrajectory rollout_trajectory(const NetSpec& spec, const NetWeights& w, const RolloutSet& set,
                                     std::span<const std::size_t> starts, int K) {
  check_net_weights(spec, w);
  check_starts(spec, set, starts, K);
  auto& t = rollout_tape<double>();
  const auto wv = net_graph::record_weights(t, w, false);
  const auto rec = record_any_rollout(t, spec, wv, set, starts, K);
  RolloutTrajectory out;
  out.s.resize(K, static_cast<Eigen::Index>(starts.size()));
  out.v.resize(K, static_cast<Eigen::Index>(starts.size()));
  for (int k = 0; k < K; ++k) {
    out.s.row(k) = t.value(rec.s[static_cast<std::size_t>(k)]);
    out.v.row(k) = t.value(rec.v[static_cast<std::size_t>(k)]);
  }
  return out;
}

std::vector<std::size_t> draw_rollout_starts(const RolloutSet& set, int h, int K, int count, std::uint64_t seed,
                                             int epoch, std::size_t batch, std::uint64_t salt) {
  if (!set.fits(h, K) || count < 1) return {};
  // Distinct odd multipliers keep (seed, epoch, batch) triples from colliding in the seed.
  SeededRng rng(seed * 0x9E3779B97F4A7C15ULL ^ static_cast<std::uint64_t>(epoch) * 0xBF58476D1CE4E5B9ULL ^
               static_cast<std::uint64_t>(batch) * 0x94D049BB133111EBULL ^ salt);
  // The valid starts of all stretches as one range [0, total): index i is start lo_j + (i - before_j).
  std::vector<std::pair<std::size_t, std::size_t>> ranges;  // (first valid start, how many)
  std::size_t total = 0;
  for (const auto& [begin, end] : set.stretches()) {
    const std::size_t need = static_cast<std::size_t>(h + K);
    if (end - begin < need) continue;
    ranges.emplace_back(begin + static_cast<std::size_t>(h - 1), end - begin - need + 1);
    total += ranges.back().second;
  }
  std::vector<std::size_t> starts(static_cast<std::size_t>(count));
  for (auto& i0 : starts) {
    std::size_t i = static_cast<std::size_t>(rng.below(total));
    for (const auto& [first, n] : ranges) {
      if (i < n) {
        i0 = first + i;
        break;
      }
      i -= n;
    }
  }
  return starts;
}

void RolloutSet::append(const std::vector<double>& s_rows, const std::vector<double>& v_rows,
                        const std::vector<double>& vl_rows, std::size_t lo, std::size_t hi,
                        const std::vector<double>* a_rows, int k) {
  if (lo > hi || hi > s_rows.size() || hi > v_rows.size() || hi > vl_rows.size() || (a_rows && hi > a_rows->size())) {
    throw std::invalid_argument("RolloutSet::append: rows outside the series");
  }
  if (k < 1) throw std::invalid_argument("RolloutSet::append: k must be >= 1");
  if (size() > 0 && (a_rows != nullptr) != (a.size() == size())) {
    throw std::invalid_argument("RolloutSet::append: every stretch has targets, or none does");
  }
  if (stretch_ends.empty() && size() > 0) stretch_ends.push_back(size());  // what was there is one stretch
  const auto b = static_cast<std::ptrdiff_t>(lo), e = static_cast<std::ptrdiff_t>(hi);
  s.insert(s.end(), s_rows.begin() + b, s_rows.begin() + e);
  v.insert(v.end(), v_rows.begin() + b, v_rows.begin() + e);
  vl.insert(vl.end(), vl_rows.begin() + b, vl_rows.begin() + e);
  if (a_rows) {
    a.insert(a.end(), a_rows->begin() + b, a_rows->begin() + e);
    // A target that reads a row past the stretch is undefined inside it (as in window_ends).
    const std::size_t undefined = std::min(hi - lo, static_cast<std::size_t>(k));
    std::fill(a.end() - static_cast<std::ptrdiff_t>(undefined), a.end(), std::numeric_limits<double>::quiet_NaN());
  }
  stretch_ends.push_back(size());
}

std::vector<std::pair<std::size_t, std::size_t>> RolloutSet::stretches() const {
  if (stretch_ends.empty()) return {{0, size()}};
  std::vector<std::pair<std::size_t, std::size_t>> out;
  std::size_t begin = 0;
  for (std::size_t end : stretch_ends) {
    out.emplace_back(begin, std::min(end, size()));
    begin = end;
  }
  return out;
}

bool RolloutSet::fits(int h, int K) const {
  for (const auto& [begin, end] : stretches())
    if (end - begin >= static_cast<std::size_t>(h + K)) return true;
  return false;
}

bool RolloutSet::valid_start(std::size_t i0, int h, int K) const {
  for (const auto& [begin, end] : stretches()) {
    if (i0 < begin || i0 >= end) continue;
    return i0 >= begin + static_cast<std::size_t>(h - 1) && i0 + static_cast<std::size_t>(K) < end;
  }
  return false;
}

StreamTerms stream_loss(const NetSpec& spec, const NetWeights& w, const RolloutSet& set,
                        std::span<const std::size_t> starts, int steps, Precision precision, NetWeights* grad) {
  if (precision == Precision::kFloat) return stream_impl<float>(spec, w, set, starts, steps, grad);
  return stream_impl<double>(spec, w, set, starts, steps, grad);
}

void release_rollout_tapes() {
  rollout_tape<float>().release();
  rollout_tape<double>().release();
}

}  // namespace racer
