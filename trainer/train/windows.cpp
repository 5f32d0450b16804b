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
void require_spread(const std::string& where, const std::array<std::pair<const char*, MeanStd>, 4>& features,
                    const char* why) {
  for (const auto& [name, ms] : features) {
    if (!(ms.std > 0) || !std::isfinite(ms.std)) throw InputError(where, 0, name, why);
  }
}

}  // namespace

void fit_normalisation(const Runs& runs, NetSpec& spec) {
  const std::vector<RowSpan>& spans = runs.split.train;
  std::size_t rows = 0, changes = 0;
  for (const RowSpan& sp : spans) {
    rows += sp.size();
    changes += sp.size() > 0 ? sp.size() - 1 : 0;
  }
  const std::string where = runs.files.size() == 1 ? runs.files[0].source : describe(runs);
  if (rows == 0) throw InputError(where, 0, "", "the train split has no rows; cannot fit the normalisation");
  // Row i of the train rows of all files together, in span order.
  std::vector<std::pair<const Trajectory*, std::size_t>> at;
  at.reserve(rows);
  for (const RowSpan& sp : spans)
    for (std::size_t i = sp.lo; i < sp.hi; ++i) at.emplace_back(&runs.file(sp), i);
  auto level = [&](auto get) { return mean_std(rows, [&](std::size_t i) { return get(*at[i].first, at[i].second); }); };
  const MeanStd s = level([](const Trajectory& t, std::size_t i) { return t.s[i]; });
  const MeanStd v = level([](const Trajectory& t, std::size_t i) { return t.v[i]; });
  const MeanStd vl = level([](const Trajectory& t, std::size_t i) { return t.vl[i]; });
  const MeanStd r = level([](const Trajectory& t, std::size_t i) { return t.r(i); });
  require_spread(where, {{{"spacing", s}, {"follower speed", v}, {"leader speed", vl}, {"relative speed", r}}},
                 "is constant over the train rows (std 0), so it cannot be normalised; the data has no "
                 "car-following dynamics to learn from");
  spec.seq_mean = {s.mean, v.mean, vl.mean, r.mean};
  spec.seq_std = {s.std, v.std, vl.std, r.std};
  spec.phy_mean = {v.mean, s.mean, r.mean};
  spec.phy_std = {v.std, s.std, r.std};
  // The per-step changes over consecutive train rows of one span: only a change-reading LSTM
  // (racer-mi) reads them, so other specs keep their defaults (and their files and checkpoint
  // identities omit them). The step from the last row of one file to the first of the next is no change.
  if (spec.seq_increments) {
    if (changes == 0) throw InputError(where, 0, "", "the train split has no two consecutive rows");
    std::vector<std::pair<const Trajectory*, std::size_t>> step;  // (file, i): the change i -> i + 1
    step.reserve(changes);
    for (const RowSpan& sp : spans)
      for (std::size_t i = sp.lo; i + 1 < sp.hi; ++i) step.emplace_back(&runs.file(sp), i);
    auto change = [&](auto get) {
      return mean_std(changes, [&](std::size_t j) {
        const Trajectory& t = *step[j].first;
        return get(t, step[j].second + 1) - get(t, step[j].second);
      });
    };
    const MeanStd ds = change([](const Trajectory& t, std::size_t i) { return t.s[i]; });
    const MeanStd dv = change([](const Trajectory& t, std::size_t i) { return t.v[i]; });
    const MeanStd dvl = change([](const Trajectory& t, std::size_t i) { return t.vl[i]; });
    const MeanStd dr = change([](const Trajectory& t, std::size_t i) { return t.r(i); });
    require_spread(where, {{{"spacing", ds}, {"follower speed", dv}, {"leader speed", dvl}, {"relative speed", dr}}},
                   "never changes from one train row to the next (std of the change 0), so the change-reading "
                   "LSTM of racer-mi has nothing to read");
    spec.inc_mean = {ds.mean, dv.mean, dvl.mean, dr.mean};
    spec.inc_std = {ds.std, dv.std, dvl.std, dr.std};
  }
}

void fit_normalisation(const Trajectory& tr, std::size_t train_end, NetSpec& spec) {
  if (train_end == 0 || train_end > tr.size()) {
    throw InputError(tr.source, 0, "", "the train split has " + std::to_string(train_end) +
                                           " rows; cannot fit the normalisation");
  }
  Runs runs;
  runs.files = {tr};
  runs.split.train = {{0, 0, train_end}};
  runs.split.test_file = {false};
  runs.split.val_file = {false};
  fit_normalisation(runs, spec);
}

NetBatch make_windows(const Trajectory& tr, const std::vector<double>& a, const std::vector<std::size_t>& ends,
                      const NetSpec& spec, const PhysicsTarget* physics) {
  const int h = spec.history_length();
  const auto B = static_cast<Eigen::Index>(ends.size());
  NetBatch b;
  b.seq.resize(B, h * NetSpec::kSeqFeatures);
  b.phy.resize(B, NetSpec::kPhyFeatures);
  b.target.resize(B);
  // Left empty without a law: net_loss would otherwise report an MSE against zeros as 'mse_physics'.
  if (physics) b.target_physics.resize(B);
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
    if (physics) b.target_physics(i) = (*physics)(tr.s[t], tr.v[t], tr.r(t));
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
  const bool physics = all.target_physics.size() > 0;
  b.target_physics.resize(physics ? B : 0);
  for (Eigen::Index i = 0; i < B; ++i) {
    const auto r = static_cast<Eigen::Index>(rows[static_cast<std::size_t>(i)]);
    b.seq.row(i) = all.seq.row(r);
    b.phy.row(i) = all.phy.row(r);
    b.target(i) = all.target(r);
    if (physics) b.target_physics(i) = all.target_physics(r);
  }
}

SplitWindows split_windows(const Runs& runs, const std::vector<RowSpan>& spans, const char* split_name,
                           const NetSpec& spec, const PhysicsTarget* physics) {
  const int h = spec.history_length();
  SplitWindows out;
  std::vector<NetBatch> parts;
  Eigen::Index total = 0;
  for (const RowSpan& sp : spans) {
    const Trajectory& tr = runs.file(sp);
    const std::vector<std::size_t> ends = window_ends(runs.accel[sp.file], sp.lo, sp.hi, h, runs.k);
    if (ends.empty()) {
      throw InputError(tr.source, 0, "",
                       std::string("the ") + split_name + " rows " + std::to_string(sp.lo) + ".." +
                           std::to_string(sp.hi) + " of this file hold no complete window of " + std::to_string(h) +
                           " rows plus the " + std::to_string(runs.k) + "-row target; the file is too short");
    }
    for (std::size_t t : ends) out.ends.push_back({sp.file, t});
    parts.push_back(make_windows(tr, runs.accel[sp.file], ends, spec, physics));
    total += parts.back().seq.rows();
  }
  if (parts.size() == 1) {
    out.batch = std::move(parts[0]);
    return out;
  }
  NetBatch& b = out.batch;
  b.seq.resize(total, h * NetSpec::kSeqFeatures);
  b.phy.resize(total, NetSpec::kPhyFeatures);
  b.target.resize(total);
  if (physics) b.target_physics.resize(total);
  Eigen::Index at = 0;
  for (const NetBatch& p : parts) {
    const Eigen::Index n = p.seq.rows();
    b.seq.middleRows(at, n) = p.seq;
    b.phy.middleRows(at, n) = p.phy;
    b.target.segment(at, n) = p.target;
    if (physics) b.target_physics.segment(at, n) = p.target_physics;
    at += n;
  }
  return out;
}

TrainingData prepare_training_data(const Runs& runs, NetSpec& spec, const PhysicsTarget* physics) {
  fit_normalisation(runs, spec);
  TrainingData d;
  d.train = split_windows(runs, runs.split.train, "train", spec, physics);
  d.val = split_windows(runs, runs.split.val, "validation", spec, physics);
  d.test = split_windows(runs, runs.split.test, "test", spec, physics);
  return d;
}

TrainingData prepare_training_data(const Trajectory& tr, double accel_interval_s, NetSpec& spec,
                                   const PhysicsTarget* physics) {
  return prepare_training_data(make_runs({tr}, accel_interval_s), spec, physics);
}

}  // namespace racer
