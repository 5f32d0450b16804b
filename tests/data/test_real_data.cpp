// The readers on the shared real ACC data (never copied into the project; skipped where absent):
// the paper's min-gap file reads to its documented values, every converted file loads, and the
// swapped-columns check keeps a safe margin on all of them.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <set>
#include <string>
#include <vector>

#include "common/error.h"
#include "data/readers.h"

namespace racer {
namespace {

namespace fs = std::filesystem;

const fs::path kReal = RACER_SHARED_DATA;

// Three pieces of CATS platoon sheet 21 whose speeds contradict their labels: their spacing changes
// follow (v_lead - v_follower) with the opposite sign (misfit ~0.04 m/s against ~0.8-1.1 m/s as
// labelled, the three highest kin_resid_rms in index.csv). The conversion took the spacing as the
// unsigned antenna distance, so it cannot tell who was in front: in that run Red-Last evidently drove
// ahead of Black-Mid. The readers are right to refuse them.
const std::set<std::string> kKnownSwapped = {
    "cats_platoon_1hz/plt_hwX_tests21_mid-last.csv",
    "cats_platoon_1hz/plt_hwX_tests21_mid-last_seg2.csv",
    "cats_platoon_1hz/plt_hwX_tests21_mid-last_seg3.csv",
};

#define SKIP_WITHOUT_REAL_DATA()                                                                   \
  if (!fs::exists(kReal / "index.csv")) GTEST_SKIP() << "real data not found at " << kReal.string()

TEST(RealData, MinGapBmwFile) {
  SKIP_WITHOUT_REAL_DATA();
  const fs::path path = kReal / "openacc_zalazone" / "dyn_p01_S_pos2_BMW_I3.csv";
  const Trajectory tr = read_trajectory(path);
  ASSERT_EQ(tr.size(), 5492u);  // index.csv: rows 5492, duration 549.1 s
  EXPECT_DOUBLE_EQ(tr.t[0], 0.0);
  EXPECT_DOUBLE_EQ(tr.vl[0], 11.127);
  EXPECT_DOUBLE_EQ(tr.v[0], 11.194);
  EXPECT_DOUBLE_EQ(tr.s[0], 15.469);
  EXPECT_NEAR(tr.t.back(), 549.1, 1e-9);
  EXPECT_NEAR(tr.dt, 0.1, 1e-9);
  const auto [mn, mx] = std::minmax_element(tr.s.begin(), tr.s.end());
  EXPECT_NEAR(*mn, 8.5, 0.005);  // index.csv: spacing_min 8.5, spacing_max 27.42
  EXPECT_NEAR(*mx, 27.42, 0.005);

  // Reading speed is measured by bench_data (performance claims live in benchmarks).
}

TEST(RealData, EveryFileLoadsAndTheSwapCheckHasMargin) {
  SKIP_WITHOUT_REAL_DATA();
  std::vector<fs::path> files;
  for (const auto& e : fs::recursive_directory_iterator(kReal)) {
    if (e.is_regular_file() && e.path().extension() == ".csv" && e.path().parent_path() != kReal) {
      files.push_back(e.path());
    }
  }
  std::sort(files.begin(), files.end());
  ASSERT_GT(files.size(), 300u);

  struct Stat {
    double ratio;
    double rms_as_given;
    double rms_swapped;
    std::string what;
  };
  std::vector<Stat> stats;
  std::size_t links = 0;
  for (const fs::path& f : files) {
    const std::string rel = fs::relative(f, kReal).generic_string();
    if (kKnownSwapped.count(rel)) {
      try {
        read_platoon(f);
        ADD_FAILURE() << rel << " loaded although its lead and follower look swapped";
      } catch (const InputError& e) {
        EXPECT_NE(std::string(e.what()).find("look swapped"), std::string::npos) << e.what();
      }
      ReadOptions off;
      off.check_kinematics = false;
      const Trajectory tr = read_trajectory(f, off);
      const KinematicCheck k = check_kinematics(tr);
      std::printf("known swapped: %s ratio %.3f (as given %.3f m/s, swapped %.3f m/s)\n", rel.c_str(), k.ratio,
                  k.rms_as_given, k.rms_swapped);
      EXPECT_LT(k.ratio, 0.1);
      continue;
    }
    Platoon p;
    try {
      p = read_platoon(f);
    } catch (const InputError& e) {
      ADD_FAILURE() << e.what();
      continue;
    }
    for (std::size_t i = 0; i < p.followers(); ++i) {
      const KinematicCheck k = check_kinematics(p.pair(i));
      stats.push_back({k.ratio, k.rms_as_given, k.rms_swapped, rel + " link " + std::to_string(i)});
      ++links;
    }
  }
  std::sort(stats.begin(), stats.end(), [](const Stat& a, const Stat& b) { return a.ratio < b.ratio; });
  ASSERT_FALSE(stats.empty());
  std::printf("kinematic check over %zu links of %zu files; threshold ratio %.2f; lowest ratios:\n", links,
              files.size(), kSwappedRatio);
  for (std::size_t i = 0; i < std::min<std::size_t>(5, stats.size()); ++i) {
    std::printf("  %.3f (as given %.3f m/s, swapped %.3f m/s) %s\n", stats[i].ratio, stats[i].rms_as_given,
                stats[i].rms_swapped, stats[i].what.c_str());
  }
  std::printf("  median %.2f, highest %.1f\n", stats[stats.size() / 2].ratio, stats.back().ratio);
  // A safe margin: every correctly labelled link is at least twice the rejection threshold.
  EXPECT_GE(stats.front().ratio, 2.0 * kSwappedRatio) << stats.front().what;
}

}  // namespace
}  // namespace racer
