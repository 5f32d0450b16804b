// Windows, normalisation and mini-batches: the reference's protocol, train statistics only.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <vector>

#include "common/error.h"
#include "data/dataset.h"
#include "common/rng.h"
#include "train/trainer.h"
#include "train/windows.h"
#include "models/ovrv.h"
#include "train_fixtures.h"

namespace racer {
namespace {

Trajectory ramp(std::size_t n) {
  Trajectory tr;
  tr.source = "test:ramp";
  for (std::size_t i = 0; i < n; ++i) {
    const double x = static_cast<double>(i);
    tr.t.push_back(0.1 * x);
    tr.s.push_back(10 + x);
    tr.v.push_back(5 + 0.5 * x);
    tr.vl.push_back(6 + 0.25 * x * x);
  }
  return tr;
}

TEST(Normalisation, UsesTrainRowsOnlyWithPopulationStd) {
  Trajectory tr = ramp(10);
  // Rows after the train split are wild: they must not move the statistics at all.
  tr.s[8] = tr.s[9] = 1e4;
  tr.v[9] = 60;
  NetSpec spec;
  fit_normalisation(tr, 8, spec);
  // s over rows 0..7 = 10..17: mean 13.5, population variance (8^2 - 1)/12 = 5.25.
  EXPECT_DOUBLE_EQ(spec.seq_mean[0], 13.5);
  EXPECT_NEAR(spec.seq_std[0], std::sqrt(5.25), 1e-12);
  EXPECT_DOUBLE_EQ(spec.seq_mean[1], 5 + 0.5 * 3.5);
  EXPECT_NEAR(spec.seq_std[1], 0.5 * std::sqrt(5.25), 1e-12);
  // vl = 6 + x^2/4: mean 6 + 140/32, r = vl - v likewise.
  EXPECT_NEAR(spec.seq_mean[2], 6 + 140.0 / 32.0, 1e-12);
  double r_mean = 0, r_sq = 0;
  for (int i = 0; i < 8; ++i) r_mean += tr.r(static_cast<std::size_t>(i)) / 8.0;
  for (int i = 0; i < 8; ++i) r_sq += std::pow(tr.r(static_cast<std::size_t>(i)) - r_mean, 2) / 8.0;
  EXPECT_NEAR(spec.seq_mean[3], r_mean, 1e-12);
  EXPECT_NEAR(spec.seq_std[3], std::sqrt(r_sq), 1e-12);
  // X_phy is (v, s, r): the same statistics in its own order.
  EXPECT_EQ(spec.phy_mean[0], spec.seq_mean[1]);
  EXPECT_EQ(spec.phy_mean[1], spec.seq_mean[0]);
  EXPECT_EQ(spec.phy_std[2], spec.seq_std[3]);
}

TEST(Normalisation, RejectsAConstantFeature) {
  Trajectory tr = ramp(10);
  for (auto& x : tr.s) x = 20;
  NetSpec spec;
  try {
    fit_normalisation(tr, 8, spec);
    FAIL() << "a constant spacing was accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "spacing");
    EXPECT_EQ(e.file(), "test:ramp");
  }
}

TEST(Windows, LayoutIsOldestFirstInPhysicalUnits) {
  const Trajectory tr = ramp(10);
  std::vector<double> a(10);
  for (std::size_t i = 0; i < 10; ++i) a[i] = 0.1 * static_cast<double>(i);
  NetSpec spec;
  spec.seq_len = 3;
  const PhysicsTarget p = [](double s, double v, double r) { return ovrv_acceleration(0.2, 0.4, 4.0, 1.2, s, v, r); };
  const NetBatch b = make_windows(tr, a, {2, 7}, spec, &p);
  ASSERT_EQ(b.seq.rows(), 2);
  ASSERT_EQ(b.seq.cols(), 12);
  for (int j = 0; j < 3; ++j) {
    const std::size_t row = 7 - 2 + static_cast<std::size_t>(j);
    EXPECT_EQ(b.seq(1, 4 * j + 0), tr.s[row]);
    EXPECT_EQ(b.seq(1, 4 * j + 1), tr.v[row]);
    EXPECT_EQ(b.seq(1, 4 * j + 2), tr.vl[row]);
    EXPECT_EQ(b.seq(1, 4 * j + 3), tr.vl[row] - tr.v[row]);
  }
  EXPECT_EQ(b.phy(1, 0), tr.v[7]);
  EXPECT_EQ(b.phy(1, 1), tr.s[7]);
  EXPECT_EQ(b.phy(1, 2), tr.r(7));
  EXPECT_EQ(b.target(0), a[2]);
  EXPECT_EQ(b.target(1), a[7]);
  EXPECT_DOUBLE_EQ(b.target_physics(1), 0.2 * (tr.s[7] - 4.0 - 1.2 * tr.v[7]) + 0.4 * tr.r(7));
  // Without a law there is no physics target at all (not a column of zeros).
  EXPECT_EQ(make_windows(tr, a, {2}, spec, nullptr).target_physics.size(), 0);
  // Past-only: one more state, the current one still last.
  spec.seq_sees_current = false;
  const NetBatch past = make_windows(tr, a, {3}, spec, nullptr);
  EXPECT_EQ(past.seq.cols(), 16);
  EXPECT_EQ(past.seq(0, 0), tr.s[0]);
  EXPECT_EQ(past.seq(0, 12), tr.s[3]);
  EXPECT_THROW(make_windows(tr, a, {1}, spec, nullptr), std::invalid_argument);
}

TEST(Windows, GatherRowsPicksTheRowsInOrder) {
  const Trajectory tr = ramp(10);
  std::vector<double> a(10, 0.0);
  NetSpec spec;
  spec.seq_len = 2;
  const NetBatch all = make_windows(tr, a, {1, 2, 3, 4, 5}, spec, nullptr);
  const std::vector<std::size_t> rows{4, 0, 2};
  const NetBatch b = gather_rows(all, rows);
  ASSERT_EQ(b.seq.rows(), 3);
  EXPECT_EQ(b.seq.row(0), all.seq.row(4));
  EXPECT_EQ(b.phy.row(1), all.phy.row(0));
  EXPECT_EQ(b.target_physics.size(), 0);
}

TEST(Windows, PreparedSplitsStayInsideTheirRows) {
  const Trajectory tr = test::ovrv_trajectory(1000);
  NetSpec spec;
  spec.seq_len = 10;
  const Runs runs = make_runs({tr}, 0.5);
  EXPECT_EQ(runs.k, 5);
  EXPECT_EQ(runs.split.train[0].hi, 800u);
  EXPECT_EQ(runs.split.test[0].lo, 900u);
  const TrainingData d = prepare_training_data(tr, 0.5, spec, nullptr);
  // Every row a window touches (t-9 .. t+5) lies in its split; all such windows are there.
  EXPECT_EQ(d.train.ends.front().row, 9u);
  EXPECT_EQ(d.train.ends.back().row, 800u - 1 - 5);
  EXPECT_EQ(d.train.ends.size(), 800u - 9 - 5);
  EXPECT_EQ(d.val.ends.front().row, 809u);
  EXPECT_EQ(d.test.ends.back().row, 1000u - 1 - 5);
  EXPECT_EQ(d.train.batch.target.size(), static_cast<Eigen::Index>(d.train.ends.size()));
  // a_t = (v_{t+5} - v_t) / 0.5
  EXPECT_NEAR(d.train.batch.target(0), (tr.v[14] - tr.v[9]) / 0.5, 1e-12);
  // The statistics come from the 800 train rows.
  NetSpec expect;
  fit_normalisation(tr, 800, expect);
  EXPECT_EQ(spec.seq_mean, expect.seq_mean);
  EXPECT_EQ(spec.phy_std, expect.phy_std);
  // Too short for a test window: a clear error, not an empty set.
  NetSpec again;
  EXPECT_THROW(prepare_training_data(test::ovrv_trajectory(60), 0.1, again, nullptr), InputError);
}

TEST(Batches, EveryTrainWindowExactlyOncePerEpochLastPartialKept) {
  const std::size_t n = 130;
  const auto bounds = batch_bounds(n, 64);
  ASSERT_EQ(bounds.size(), 3u);
  EXPECT_EQ(bounds[2].second - bounds[2].first, 2u);  // the partial batch is kept, not dropped
  SeededRng rng(5);
  for (int epoch = 0; epoch < 3; ++epoch) {
    const auto order = random_permutation(n, rng);
    std::vector<int> seen(n, 0);
    std::size_t covered = 0;
    for (const auto& [begin, end] : bounds) {
      EXPECT_EQ(begin, covered);  // consecutive, no gaps or overlaps
      for (std::size_t i = begin; i < end; ++i) ++seen[order[i]];
      covered = end;
    }
    EXPECT_EQ(covered, n);
    for (std::size_t i = 0; i < n; ++i) EXPECT_EQ(seen[i], 1) << "window " << i << " in epoch " << epoch;
  }
  EXPECT_EQ(batch_bounds(64, 64).size(), 1u);
  EXPECT_TRUE(batch_bounds(0, 64).empty());
}

}  // namespace
}  // namespace racer
