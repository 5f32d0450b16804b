// The catalogue's grouping and hold-out rules (data/run_groups.h) on file names alone: which file
// goes to which car and run, the natural order of runs, which runs are held out, and bad names.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <string>
#include <vector>

#include <unistd.h>

#include "common/atomic_file.h"
#include "common/error.h"
#include "data/run_groups.h"

namespace racer {
namespace {

namespace fs = std::filesystem;

const RunGroup& group(const Grouping& g, const std::string& id) {
  const auto it = std::find_if(g.groups.begin(), g.groups.end(), [&](const RunGroup& x) { return x.id == id; });
  if (it == g.groups.end()) throw std::runtime_error("no group " + id);
  return *it;
}

TEST(RunGroups, OpenAccNamesGiveCarSettingAndRunAndSegmentsJoinTheirRun) {
  const RunFileKey a = openacc_key("/data/dyn_p01_S_pos2_BMW_I3.csv");
  EXPECT_EQ(a.car, "BMW_I3");
  EXPECT_EQ(a.setting, "S");
  EXPECT_EQ(a.run, "dyn_p01");
  EXPECT_EQ(a.id(), "BMW_I3_S");
  const RunFileKey seg = openacc_key("hdl_p02_L_pos10_AUDI_A4_seg2.csv");
  EXPECT_EQ(seg.car, "AUDI_A4");
  EXPECT_EQ(seg.setting, "L");
  EXPECT_EQ(seg.run, "hdl_p02");
  const RunFileKey asta = openacc_key("asta_p7_pos3_car3.csv");
  EXPECT_EQ(asta.id(), "asta_car3");
  EXPECT_EQ(asta.run, "asta_p7");
  EXPECT_EQ(asta.setting, "");
  for (const char* bad : {"synth.csv", "dyn_p01_X_pos2_BMW_I3.csv", "dyn_p01_S_BMW_I3.csv", "asta_p7_car3.csv"}) {
    try {
      openacc_key(bad);
      ADD_FAILURE() << bad << " was accepted";
    } catch (const InputError& e) {
      EXPECT_EQ(e.file(), bad);
      EXPECT_NE(std::string(e.what()).find("--group index or --group folder"), std::string::npos) << e.what();
    }
  }
}

TEST(RunGroups, NaturalOrderComparesNumbersAsNumbers) {
  EXPECT_TRUE(natural_less("dyn_p2", "dyn_p10"));
  EXPECT_FALSE(natural_less("dyn_p10", "dyn_p2"));
  EXPECT_TRUE(natural_less("dyn_p26", "hdl_p01"));  // dynamic runs before handling runs
  EXPECT_TRUE(natural_less("asta_p7", "asta_p8"));
  EXPECT_TRUE(natural_less("run9.csv", "run10.csv"));
  EXPECT_FALSE(natural_less("a", "a"));
}

// Which file goes where: cars and settings apart, a run's segments together, the last run (two
// from 10 runs) tested, the last of the rest validating from 3, fewer than min_runs left out.
TEST(RunGroups, HoldOutRuleOnOpenAccNames) {
  std::vector<std::string> files;
  // BMW_I3 S: 5 runs (dyn_p01, dyn_p04, dyn_p10 with a second segment, hdl_p01, hdl_p02).
  for (const char* f : {"dyn_p01_S_pos2_BMW_I3.csv", "dyn_p10_S_pos2_BMW_I3.csv", "dyn_p10_S_pos2_BMW_I3_seg2.csv",
                        "dyn_p04_S_pos3_BMW_I3.csv", "hdl_p02_S_pos2_BMW_I3.csv", "hdl_p01_S_pos4_BMW_I3.csv"}) {
    files.push_back(std::string("z/") + f);
  }
  // BMW_I3 L: 2 runs: one trains, one tests, the validation is the tail of the training run.
  files.push_back("z/dyn_p02_L_pos2_BMW_I3.csv");
  files.push_back("z/dyn_p16_L_pos2_BMW_I3.csv");
  // TESLA_MODELX S: 11 runs, two held out.
  for (int i = 1; i <= 11; ++i) files.push_back("z/dyn_p" + std::to_string(i) + "_S_pos5_TESLA_MODELX.csv");
  // One run only: left out.
  files.push_back("z/dyn_p01_S_pos9_MAZDA_3.csv");
  // AstaZero car 3: p7 trains, p8 tests.
  files.push_back("a/asta_p8_pos3_car3.csv");
  files.push_back("a/asta_p7_pos3_car3.csv");

  const Grouping g = group_runs(files, GroupingOptions{});
  ASSERT_EQ(g.groups.size(), 4u);
  ASSERT_EQ(g.left_out.size(), 1u);
  EXPECT_EQ(g.left_out[0], "MAZDA_3_S: 1 run(s)");

  const RunGroup& s = group(g, "BMW_I3_S");
  EXPECT_EQ(s.runs, (std::vector<std::string>{"dyn_p01", "dyn_p04", "dyn_p10", "hdl_p01", "hdl_p02"}));
  EXPECT_EQ(s.test_runs, (std::vector<std::string>{"hdl_p02"}));
  EXPECT_EQ(s.validation_runs, (std::vector<std::string>{"hdl_p01"}));
  EXPECT_EQ(s.train_runs, (std::vector<std::string>{"dyn_p01", "dyn_p04", "dyn_p10"}));
  EXPECT_EQ(s.train, (std::vector<std::string>{"z/dyn_p01_S_pos2_BMW_I3.csv", "z/dyn_p04_S_pos3_BMW_I3.csv",
                                               "z/dyn_p10_S_pos2_BMW_I3.csv", "z/dyn_p10_S_pos2_BMW_I3_seg2.csv"}));
  EXPECT_EQ(s.validation, (std::vector<std::string>{"z/hdl_p01_S_pos4_BMW_I3.csv"}));
  EXPECT_EQ(s.test, (std::vector<std::string>{"z/hdl_p02_S_pos2_BMW_I3.csv"}));

  const RunGroup& l = group(g, "BMW_I3_L");
  EXPECT_EQ(l.train_runs, (std::vector<std::string>{"dyn_p02"}));
  EXPECT_TRUE(l.validation.empty());
  EXPECT_EQ(l.test_runs, (std::vector<std::string>{"dyn_p16"}));

  const RunGroup& x = group(g, "TESLA_MODELX_S");
  EXPECT_EQ(x.test_runs, (std::vector<std::string>{"dyn_p10", "dyn_p11"}));
  EXPECT_EQ(x.validation_runs, (std::vector<std::string>{"dyn_p9"}));
  EXPECT_EQ(x.train_runs.size(), 8u);

  const RunGroup& a = group(g, "asta_car3");
  EXPECT_EQ(a.train, (std::vector<std::string>{"a/asta_p7_pos3_car3.csv"}));
  EXPECT_EQ(a.test, (std::vector<std::string>{"a/asta_p8_pos3_car3.csv"}));

  // No file is in two roles, and every file of a kept car is in one.
  for (const RunGroup& grp : g.groups) {
    std::vector<std::string> all = grp.train;
    all.insert(all.end(), grp.validation.begin(), grp.validation.end());
    all.insert(all.end(), grp.test.begin(), grp.test.end());
    std::vector<std::string> sorted = all;
    std::sort(sorted.begin(), sorted.end());
    EXPECT_EQ(std::adjacent_find(sorted.begin(), sorted.end()), sorted.end()) << grp.id;
    std::size_t n = 0;
    for (const auto& r : grp.run_files) n += r.size();
    EXPECT_EQ(all.size(), n) << grp.id;
  }

  GroupingOptions four;
  four.min_runs = 4;
  EXPECT_EQ(group_runs(files, four).groups.size(), 2u);  // BMW_I3 L and asta_car3 left out
}

TEST(RunGroups, FolderAndIndexRules) {
  const fs::path dir = fs::temp_directory_path() / ("racer_run_groups_" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir / "carA");
  const std::vector<std::string> files{(dir / "carA" / "run10.csv").string(), (dir / "carA" / "run2.csv").string(),
                                       (dir / "carB" / "x.csv").string(), (dir / "carB" / "y.csv").string()};
  GroupingOptions folder;
  folder.rule = GroupRule::kFolder;
  const Grouping g = group_runs(files, folder);
  ASSERT_EQ(g.groups.size(), 2u);
  EXPECT_EQ(group(g, "carA").train_runs, (std::vector<std::string>{"run2"}));
  EXPECT_EQ(group(g, "carA").test_runs, (std::vector<std::string>{"run10"}));

  // index.csv: files relative to its folder; the follower and setting make the car, `run` the run.
  write_file_atomically(dir / "index.csv",
                        "file,dataset,run,setting,follower\n"
                        "carA/run10.csv,d,r2,S,BMW\n"
                        "carA/run2.csv,d,r1,S,BMW\n"
                        "carB/x.csv,d,r1,L,BMW\n"
                        "carB/y.csv,d,r3,L,BMW\n",
                        Overwrite::kYes);
  GroupingOptions index;
  index.rule = GroupRule::kIndex;
  index.index = dir / "index.csv";
  const Grouping gi = group_runs(files, index);
  ASSERT_EQ(gi.groups.size(), 2u);
  EXPECT_EQ(group(gi, "BMW_S").test, (std::vector<std::string>{files[0]}));
  EXPECT_EQ(group(gi, "BMW_L").train, (std::vector<std::string>{files[2]}));

  // A file the index lacks, and an index without a needed column, name what is wrong.
  try {
    group_runs({(dir / "carC" / "z.csv").string()}, index);
    ADD_FAILURE() << "a file the index lacks was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("carC/z.csv"), std::string::npos) << e.what();
  }
  write_file_atomically(dir / "index.csv", "file,run,setting\ncarA/run2.csv,r1,S\n", Overwrite::kYes);
  try {
    group_runs(files, index);
    ADD_FAILURE() << "an index without follower was accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "follower");
  }
  EXPECT_THROW(parse_group_rule("name"), InputError);

  // An index listing a file twice, a car id that cannot name a folder, two folders of one name.
  write_file_atomically(dir / "index.csv", "file,run,setting,follower\ncarA/run2.csv,r1,S,BMW\ncarA/run2.csv,r2,S,BMW\n",
                        Overwrite::kYes);
  try {
    group_runs(files, index);
    ADD_FAILURE() << "a file listed twice was accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.line(), 3u);
  }
  write_file_atomically(dir / "index.csv", "file,run,setting,follower\ncarA/run2.csv,r1,S,../x\n", Overwrite::kYes);
  EXPECT_THROW(group_runs({files[1]}, index), InputError);
  try {
    group_runs({(dir / "carA" / "r.csv").string(), (dir / "other" / "carA" / "r.csv").string()}, folder);
    ADD_FAILURE() << "two folders named carA became one car";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("rename one of the folders"), std::string::npos) << e.what();
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace racer
