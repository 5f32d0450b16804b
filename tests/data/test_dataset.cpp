// Targets, splits, windows and fingerprints against hand-computed small cases (the protocol of the
// PyTorch reference, ../shared/reference/racer_ref.py).
#include <gtest/gtest.h>

#include <cmath>

#include "common/error.h"
#include "data/dataset.h"
#include "data/readers.h"
#include "data_test_util.h"

namespace racer {
namespace {

Trajectory small_case() {
  Trajectory tr;
  tr.source = "small";
  tr.dt = 0.1;
  tr.v = {10.0, 10.5, 11.0, 11.0, 10.0, 10.0, 10.2, 10.2, 10.2, 10.0};
  for (std::size_t i = 0; i < tr.v.size(); ++i) {
    tr.t.push_back(0.1 * static_cast<double>(i));
    tr.vl.push_back(11.0);
    tr.s.push_back(20.0);
  }
  return tr;
}

TEST(Dataset, TargetSteps) {
  const Trajectory tr = small_case();
  EXPECT_EQ(target_steps(tr, 0.1), 1);
  EXPECT_EQ(target_steps(tr, 0.3), 3);  // 0.3 / 0.1 = 2.9999999999999996: whole within 1e-6
  EXPECT_EQ(target_steps(tr, 0.5), 5);
  test::expect_input_error([&] { target_steps(tr, 0.15); }, 0, "", "not a whole number of time steps");
  test::expect_input_error([&] { target_steps(tr, 0.0); }, 0, "", "positive number of seconds");
  test::expect_input_error([&] { target_steps(tr, -0.1); }, 0, "", "positive number of seconds");
  test::expect_input_error([&] { target_steps(tr, std::nan("")); }, 0, "", "positive number of seconds");
  test::expect_input_error([&] { target_steps(tr, 1.0); }, 0, "", "only 10 rows");
  // dt as the readers compute it (mean step of a 0.1 s grid written to 0.001)
  const Trajectory read = read_trajectory(test::fixture("pair_clean.csv"));
  EXPECT_EQ(target_steps(read, 0.5), 5);
}

TEST(Dataset, TargetAcceleration) {
  const Trajectory tr = small_case();
  const auto a1 = target_acceleration(tr, 1);
  const double want1[] = {5, 5, 0, -10, 0, 2, 0, 0, -2};
  ASSERT_EQ(a1.size(), 10u);
  for (int i = 0; i < 9; ++i) EXPECT_NEAR(a1[i], want1[i], 1e-9) << i;
  EXPECT_TRUE(std::isnan(a1[9]));
  const auto a2 = target_acceleration(tr, 2);
  const double want2[] = {5, 2.5, -5, -5, 1, 1, 0, -1};
  for (int i = 0; i < 8; ++i) EXPECT_NEAR(a2[i], want2[i], 1e-9) << i;
  EXPECT_TRUE(std::isnan(a2[8]));
  EXPECT_TRUE(std::isnan(a2[9]));
}

TEST(Dataset, ChronologicalSplit) {
  const SplitRows s10 = chronological_split(10);
  EXPECT_EQ(s10.n, 10u);
  EXPECT_EQ(s10.train_end, 8u);
  EXPECT_EQ(s10.val_end, 9u);
  const SplitRows s7 = chronological_split(7);  // int(5.6), int(6.3)
  EXPECT_EQ(s7.train_end, 5u);
  EXPECT_EQ(s7.val_end, 6u);
  const SplitRows s = chronological_split(5492);  // the min-gap BMW file: Python gives 4393, 4942
  EXPECT_EQ(s.train_end, 4393u);
  EXPECT_EQ(s.val_end, 4942u);
  const SplitRows half = chronological_split(100, 0.5, 0.25);
  EXPECT_EQ(half.train_end, 50u);
  EXPECT_EQ(half.val_end, 75u);
  EXPECT_EQ(chronological_split(0).val_end, 0u);
  EXPECT_THROW(chronological_split(10, 0.9, 0.2), InputError);
  EXPECT_THROW(chronological_split(10, 0.0, 0.1), InputError);
  EXPECT_THROW(chronological_split(10, 0.8, -0.1), InputError);
}

TEST(Dataset, WindowEnds) {
  const Trajectory tr = small_case();
  auto a = target_acceleration(tr, 1);
  // train rows [0, 8), L = 3, k = 1: t - 2 >= 0 and t + 1 < 8
  EXPECT_EQ(window_ends(a, 0, 8, 3, 1), (std::vector<std::size_t>{2, 3, 4, 5, 6}));
  // validation rows [8, 9): a 3-row window cannot fit
  EXPECT_TRUE(window_ends(a, 8, 9, 3, 1).empty());
  // a non-finite target is skipped; the last row has none anyway
  a[5] = std::nan("");
  EXPECT_EQ(window_ends(a, 2, 10, 2, 1), (std::vector<std::size_t>{3, 4, 6, 7, 8}));
  EXPECT_EQ(window_ends(a, 0, 10, 1, 0), (std::vector<std::size_t>{0, 1, 2, 3, 4, 6, 7, 8}));
  EXPECT_THROW(window_ends(a, 0, 11, 3, 1), std::invalid_argument);
  EXPECT_THROW(window_ends(a, 0, 10, 0, 1), std::invalid_argument);
}

TEST(Dataset, WindowEndsStayInsideTheirSplit) {
  Trajectory tr = small_case();
  tr.v.clear();
  tr.t.clear();
  for (int i = 0; i < 1000; ++i) {
    tr.t.push_back(0.1 * i);
    tr.v.push_back(10.0 + std::sin(0.01 * i));
  }
  const int k = 5, L = 10;
  const auto a = target_acceleration(tr, k);
  const SplitRows sp = chronological_split(tr.t.size());
  const std::size_t bounds[][2] = {{0, sp.train_end}, {sp.train_end, sp.val_end}, {sp.val_end, sp.n}};
  for (const auto& b : bounds) {
    const auto ends = window_ends(a, b[0], b[1], L, k);
    ASSERT_FALSE(ends.empty());
    EXPECT_EQ(ends.front(), b[0] + L - 1);
    EXPECT_EQ(ends.back(), b[1] - k - 1);
    EXPECT_EQ(ends.size(), b[1] - b[0] - (L - 1) - k);
    for (std::size_t t : ends) {
      EXPECT_GE(t + 1, b[0] + L);
      EXPECT_LT(t + k, b[1]);
    }
  }
}

TEST(Dataset, Fingerprint) {
  Trajectory tr;
  tr.dt = 0.1;
  tr.t = {0.0, 0.1, 0.2};
  tr.vl = {12.0, 12.0, 12.0};
  tr.v = {10.0, 10.2, 10.4};
  tr.s = {20.0, 20.19, 20.36};
  // Independently computed: FNV-1a 64 over struct.pack('<d') of dt, t, vl, v, s in Python.
  EXPECT_EQ(fingerprint(tr), "f3fbd13ddb90aaab");
  Trajectory moved = tr;
  moved.s[2] = std::nextafter(moved.s[2], 100.0);
  EXPECT_NE(fingerprint(moved), fingerprint(tr));
  Trajectory renamed = tr;
  renamed.source = "elsewhere";  // the data, not its name
  EXPECT_EQ(fingerprint(renamed), fingerprint(tr));
}

}  // namespace
}  // namespace racer
