// Chaining the pair files of one platoon's links (read_platoon_chain): files cut from the source at
// different times are aligned by the vehicle they share and cut to the common rows; files that are
// not consecutive links, or have another step, are rejected naming the file.
#include <filesystem>
#include <random>

#include <gtest/gtest.h>

#include "common/atomic_file.h"
#include "common/error.h"
#include "data/readers.h"
#include "eval/sim_data.h"

namespace racer {
namespace {

const testing::Law kOvrv = [](double s, double v, double vl) { return 0.1 * (s - 5.0 - 1.2 * v) + 0.8 * (vl - v); };

// Rows [from, from + n) of a link as its own pair file, time from 0.
std::filesystem::path write_link(const std::filesystem::path& dir, const std::string& name, const Trajectory& d,
                                 std::size_t from, std::size_t n) {
  Trajectory cut;
  cut.source = name;
  cut.dt = d.dt;
  for (std::size_t k = 0; k < n; ++k) {
    cut.t.push_back(0.1 * static_cast<double>(k));
    cut.vl.push_back(d.vl[from + k]);
    cut.v.push_back(d.v[from + k]);
    cut.s.push_back(d.s[from + k]);
  }
  const auto path = dir / name;
  write_file_atomically(path, format_pair_csv(cut), Overwrite::kYes);
  return path;
}

class PlatoonChainTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() / ("racer_chain_" + std::to_string(std::random_device{}()));
    std::filesystem::create_directories(dir_);
    a_ = testing::simulate_follower(kOvrv, 1200, 25.0, 15.0);
    b_ = testing::simulate_behind(kOvrv, a_.v, 22.0, 14.0);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  std::filesystem::path dir_;
  Trajectory a_, b_;
};

TEST_F(PlatoonChainTest, AlignsFilesCutAtDifferentTimesByTheSharedVehicle) {
  // File 1 starts 3 rows later than file 0 and ends 5 rows earlier.
  const auto f0 = write_link(dir_, "pos2.csv", a_, 0, 1100);
  const auto f1 = write_link(dir_, "pos3.csv", b_, 3, 1100 - 3 - 5);
  const PlatoonChain c = read_platoon_chain({f0, f1});
  ASSERT_EQ(c.first_row.size(), 2u);
  EXPECT_EQ(c.first_row[0], 3u);  // platoon row 0 is source row 3
  EXPECT_EQ(c.first_row[1], 0u);
  EXPECT_EQ(c.file_rows[0], 1100u);
  const Platoon& p = c.platoon;
  ASSERT_EQ(p.followers(), 2u);
  EXPECT_EQ(p.size(), 1100u - 3u - 5u);
  for (std::size_t k = 0; k < p.size(); ++k) {
    ASSERT_NEAR(p.speed[0][k], a_.vl[k + 3], 1e-6);
    ASSERT_NEAR(p.speed[1][k], a_.v[k + 3], 1e-6);
    ASSERT_NEAR(p.speed[2][k], b_.v[k + 3], 1e-6);
    ASSERT_NEAR(p.gap[1][k], b_.s[k + 3], 1e-6);
  }
  EXPECT_EQ(p.source, f0.string() + "," + f1.string());
}

TEST_F(PlatoonChainTest, RejectsFilesThatAreNotConsecutiveLinks) {
  const auto f0 = write_link(dir_, "pos2.csv", a_, 0, 1100);
  const auto other = testing::simulate_follower(kOvrv, 1200, 30.0, 10.0);  // a follower of the same leader
  const auto f1 = write_link(dir_, "pos3.csv", other, 0, 1100);
  try {
    read_platoon_chain({f0, f1});
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), f1.string());
    EXPECT_EQ(e.field(), "lead_speed_mps");
    EXPECT_NE(std::string(e.what()).find("not consecutive links"), std::string::npos) << e.what();
  }
  // Reversed order: the second file's leader is not the first one's follower either.
  const auto g1 = write_link(dir_, "pos3b.csv", b_, 0, 1100);
  EXPECT_THROW(read_platoon_chain({g1, f0}), InputError);
}

}  // namespace
}  // namespace racer
