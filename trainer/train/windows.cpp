#include "train/windows.h"

#include <array>
#include <cmath>
#include <stdexcept>
#include <string>
#include <utility>

#include "common/error.h"

namespace racer {
namespace {

struct MeanStd {
  double mean = 0, std = 0;
};

template <class F>
MeanStd mean_std(std::size_t n, F&& value) {
  // Two passes: the one-pass formula loses digits when the mean is large against the spread
  // (spacings of 30 m varying by centimetres).
  double sum = 0;
  for (std::size_t i = 0; i < n; ++i) sum += value(i);
  const double mean = sum / static_cast<double>(n);
  double sq = 0;
  for (std::size_t i = 0; i < n; ++i) sq += (value(i) - mean) * (value(i) - mean);
  return {mean, std::sqrt(sq / static_cast<double>(n))};
}

// An InputError naming the first of the four features whose std is not a positive number.
void require_spread(const Trajectory& tr, const std::array<std::pair<const char*, MeanStd>, 4>& features,
                    const char* why) {
  for (const auto& [name, ms] : features) {
    if (!(ms.std > 0) || !std::isfinite(ms.std)) throw InputError(tr.source, 0, name, why);
  }
}

}  // namespace

void fit_normalisation(const Trajectory& tr, std::size_t train_end, NetSpec& spec) {
  if (train_end == 0 || train_end > tr.size()) {
    throw InputError(tr.source, 0, "", "the train split has " + std::to_string(train_end) +
                                           " rows; cannot fit the normalisation");
  }
  const MeanStd s = mean_std(train_end, [&](std::size_t i) { return tr.s[i]; });
  const MeanStd v = mean_std(train_end, [&](std::size_t i) { return tr.v[i]; });
  const MeanStd vl = mean_std(train_end, [&](std::size_t i) { return tr.vl[i]; });
  const MeanStd r = mean_std(train_end, [&](std::size_t i) { return tr.r(i); });
  require_spread(tr, {{{"spacing", s}, {"follower speed", v}, {"leader speed", vl}, {"relative speed", r}}},
                 "is constant over the train rows (std 0), so it cannot be normalised; the data has no "
                 "car-following dynamics to learn from");
  spec.seq_mean = {s.mean, v.mean, vl.mean, r.mean};
  spec.seq_std = {s.std, v.std, vl.std, r.std};
  spec.phy_mean = {v.mean, s.mean, r.mean};
  spec.phy_std = {v.std, s.std, r.std};
  // The per-step changes over consecutive train rows: only a change-reading LSTM (racer-mi) reads
  // them, so other specs keep their defaults (and their files and checkpoint identities omit them).
  if (spec.seq_increments) {
    const std::size_t n = train_end - 1;
    const MeanStd ds = mean_std(n, [&](std::size_t i) { return tr.s[i + 1] - tr.s[i]; });
    const MeanStd dv = mean_std(n, [&](std::size_t i) { return tr.v[i + 1] - tr.v[i]; });
    const MeanStd dvl = mean_std(n, [&](std::size_t i) { return tr.vl[i + 1] - tr.vl[i]; });
    const MeanStd dr = mean_std(n, [&](std::size_t i) { return tr.r(i + 1) - tr.r(i); });
    require_spread(tr, {{{"spacing", ds}, {"follower speed", dv}, {"leader speed", dvl}, {"relative speed", dr}}},
                   "never changes from one train row to the next (std of the change 0), so the change-reading "
                   "LSTM of racer-mi has nothing to read");
    spec.inc_mean = {ds.mean, dv.mean, dvl.mean, dr.mean};
    spec.inc_std = {ds.std, dv.std, dvl.std, dr.std};
  }
}

NetBatch make_windows(const Trajectory& tr, const std::vector<double>& a, const std::vector<std::size_t>& ends,
                      const NetSpec& spec, const OvrvParams* ovrv) {
  const int h = spec.history_length();
  const auto B = static_cast<Eigen::Index>(ends.size());
  NetBatch b;
  b.seq.resize(B, h * NetSpec::kSeqFeatures);
  b.phy.resize(B, NetSpec::kPhyFeatures);
  b.target.resize(B);
  // Left empty without OVRV: net_loss would otherwise report an MSE against zeros as 'mse_ovrv'.
  if (ovrv) b.target_ovrv.resize(B);
  for (Eigen::Index i = 0; i < B; ++i) {
    const std::size_t t = ends[static_cast<std::size_t>(i)];
    if (t + 1 < static_cast<std::size_t>(h) || t >= tr.size() || t >= a.size()) {
      throw std::invalid_argument("make_windows: window end " + std::to_string(t) + " out of range");
    }
    for (int j = 0; j < h; ++j) {
      const std::size_t row = t + 1 - static_cast<std::size_t>(h) + static_cast<std::size_t>(j);
      b.seq(i, 4 * j + 0) = tr.s[row];
      b.seq(i, 4 * j + 1) = tr.v[row];
      b.seq(i, 4 * j + 2) = tr.vl[row];
      b.seq(i, 4 * j + 3) = tr.r(row);
    }
    b.phy(i, 0) = tr.v[t];
    b.phy(i, 1) = tr.s[t];
    b.phy(i, 2) = tr.r(t);
    b.target(i) = a[t];
    if (ovrv) {
      b.target_ovrv(i) = ovrv_acceleration(ovrv->k1, ovrv->k2, ovrv->eta, ovrv->tau, tr.s[t], tr.v[t], tr.r(t));
    }
  }
  return b;
}

NetBatch gather_rows(const NetBatch& all, std::span<const std::size_t> rows) {
  NetBatch b;
  gather_rows_into(all, rows, b);
  return b;
}

void gather_rows_into(const NetBatch& all, std::span<const std::size_t> rows, NetBatch& b) {
  const auto B = static_cast<Eigen::Index>(rows.size());
  // Eigen's resize is a no-op for an unchanged size, so a reused `b` allocates only when B changes.
  b.seq.resize(B, all.seq.cols());
  b.phy.resize(B, all.phy.cols());
  b.target.resize(B);
  const bool ovrv = all.target_ovrv.size() > 0;
  b.target_ovrv.resize(ovrv ? B : 0);
  for (Eigen::Index i = 0; i < B; ++i) {
    const auto r = static_cast<Eigen::Index>(rows[static_cast<std::size_t>(i)]);
    b.seq.row(i) = all.seq.row(r);
    b.phy.row(i) = all.phy.row(r);
    b.target(i) = all.target(r);
    if (ovrv) b.target_ovrv(i) = all.target_ovrv(r);
  }
}

TrainingData prepare_training_data(const Trajectory& tr, double accel_interval_s, NetSpec& spec,
                                   const OvrvParams* ovrv) {
  TrainingData d;
  d.k = target_steps(tr, accel_interval_s);
  d.accel = target_acceleration(tr, d.k);
  d.split = chronological_split(tr.size());
  fit_normalisation(tr, d.split.train_end, spec);
  const int h = spec.history_length();
  const std::pair<SplitWindows*, std::pair<std::size_t, std::size_t>> splits[] = {
      {&d.train, {0, d.split.train_end}},
      {&d.val, {d.split.train_end, d.split.val_end}},
      {&d.test, {d.split.val_end, d.split.n}}};
  const char* names[] = {"train", "validation", "test"};
  int which = 0;
  for (const auto& [windows, range] : splits) {
    windows->ends = window_ends(d.accel, range.first, range.second, h, d.k);
    if (windows->ends.empty()) {
      throw InputError(tr.source, 0, "",
                       std::string("the ") + names[which] + " split (rows " + std::to_string(range.first) +
                           ".." + std::to_string(range.second) + ") holds no complete window of " +
                           std::to_string(h) + " rows plus the " + std::to_string(d.k) +
                           "-row target; the file is too short");
    }
    windows->batch = make_windows(tr, d.accel, windows->ends, spec, ovrv);
    ++which;
  }
  return d;
}

}  // namespace racer
