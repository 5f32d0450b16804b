// Rollout training: the closed loop recorded on the autodiff tape (see rollout_loss.h).
#include "train/rollout_loss.h"

#include <algorithm>
#include <stdexcept>
#include <string>

#include "autodiff/ops.h"
#include "train/net_graph.h"
#include "train/rng.h"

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
    // The paper's explicit Euler, as integrate_step(kPaperEuler, clamp_v = true): spacing moves
    // with the old speeds, the new speed is clamped at 0.
    const Var s_next = lincomb(t, s, S(1), sub(t, vl, v), static_cast<S>(dt));
    const Var v_next = relu(t, lincomb(t, v, S(1), a, static_cast<S>(dt)));
    const Var vl_next = row_leaf(set.vl, k + 1);
    s = s_next;
    v = v_next;
    vl = vl_next;
    rec.s.push_back(s);
    rec.v.push_back(v);
    push_row(s, v, vl);
  }
  // Spacing errors against the true states after steps 1..K, all starts at once.
  Var s_true;
  auto& St = t.leaf_in_place(1, K * B, false, &s_true);
  for (int k = 0; k < K; ++k)
    for (int b = 0; b < B; ++b)
      St(0, k * B + b) = static_cast<S>(set.s[starts[static_cast<std::size_t>(b)] + static_cast<std::size_t>(k + 1)]);
  const Var s_all = K == 1 ? rec.s[0] : concat_cols(t, rec.s);
  rec.spacing_mse = mean(t, square(t, sub(t, s_all, s_true)));
  return rec;
}

template <class S>
RolloutTerms loss_impl(const NetSpec& spec, const NetWeights& w, const RolloutSet& set,
                       std::span<const std::size_t> starts, int K, NetWeights* grad) {
  check_net_weights(spec, w);
  check_starts(spec, set, starts, K);
  auto& t = rollout_tape<S>();
  const auto wv = net_graph::record_weights(t, w, grad != nullptr);
  const auto rec = record_rollout(t, spec, wv, set, starts, K);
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
  const auto rec = record_rollout(t, spec, wv, set, starts, K);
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
                                             int epoch, std::size_t batch) {
  if (!set.fits(h, K) || count < 1) return {};
  // Distinct odd multipliers keep (seed, epoch, batch) triples from colliding in the seed.
  TrainRng rng(seed * 0x9E3779B97F4A7C15ULL ^ static_cast<std::uint64_t>(epoch) * 0xBF58476D1CE4E5B9ULL ^
               static_cast<std::uint64_t>(batch) * 0x94D049BB133111EBULL ^ 0x5A17ULL);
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
                        const std::vector<double>& vl_rows, std::size_t lo, std::size_t hi) {
  if (lo > hi || hi > s_rows.size() || hi > v_rows.size() || hi > vl_rows.size()) {
    throw std::invalid_argument("RolloutSet::append: rows outside the series");
  }
  if (stretch_ends.empty() && size() > 0) stretch_ends.push_back(size());  // what was there is one stretch
  const auto b = static_cast<std::ptrdiff_t>(lo), e = static_cast<std::ptrdiff_t>(hi);
  s.insert(s.end(), s_rows.begin() + b, s_rows.begin() + e);
  v.insert(v.end(), v_rows.begin() + b, v_rows.begin() + e);
  vl.insert(vl.end(), vl_rows.begin() + b, vl_rows.begin() + e);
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

void release_rollout_tapes() {
  rollout_tape<float>().release();
  rollout_tape<double>().release();
}

}  // namespace racer
