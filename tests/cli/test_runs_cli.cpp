// Several runs of one car through the commands, as a user runs them: bad sets (a glob that matches
// nothing, mixed formats or time steps, a file too short for a window) exit 2 naming the file;
// leave-runs-out compare and evaluate report every test file and the pooled figures; whole
// validation runs (--val-files) are refused where they cannot work and reported where they are used.
#include <gtest/gtest.h>

#include <filesystem>
#include <string>
#include <vector>

#include <unistd.h>

#include <nlohmann/json.hpp>

#include "common/atomic_file.h"
#include "common/run_program.h"
#include "data/readers.h"
#include "data/synth.h"

namespace racer {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using test::run_program;
using test::slurp;

const std::string kBinary = std::string(RACER_BINARY_DIR) + "/bin/racer-train";
const std::vector<std::string> kTiny{"--layers", "1", "--hidden", "8", "--dense", "8", "--merge", "8",
                                     "--epochs", "2", "--threads", "1"};

class RunsCli : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!fs::exists(kBinary)) GTEST_SKIP() << "racer-train not built at " << kBinary;
    dir_ = fs::temp_directory_path() /
           ("racer_runs_cli_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()) + "_" +
            std::to_string(getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    for (int i = 0; i < 3; ++i) {  // three runs of one (synthetic) car
      SynthOptions so;
      so.seed = static_cast<std::uint64_t>(10 + i);
      so.duration_s = 100 + 30 * i;
      runs_.push_back(dir_ / ("run" + std::to_string(i) + ".csv"));
      write_file_atomically(runs_.back(), format_pair_csv(generate_synth(so).trajectory), Overwrite::kNo);
    }
  }
  void TearDown() override {
    if (!dir_.empty()) fs::remove_all(dir_);
  }
  test::ProgramOutcome racer(std::vector<std::string> args, const std::vector<std::string>& extra = {}) {
    args.insert(args.end(), extra.begin(), extra.end());
    return run_program(kBinary, args, dir_);
  }
  // A bad input: exit 2, and the message names `who` and says `what`.
  void expect_refused(const test::ProgramOutcome& o, const std::string& who, const std::string& what) {
    EXPECT_EQ(o.exit_code, 2) << o.err;
    EXPECT_NE(o.err.find(who), std::string::npos) << o.err;
    EXPECT_NE(o.err.find(what), std::string::npos) << o.err;
  }
  fs::path dir_;
  std::vector<fs::path> runs_;
};

TEST_F(RunsCli, BadSetsExitTwoNamingTheFile) {
  const std::string glob = (dir_ / "nomatch_*.csv").string();
  const std::string out = (dir_ / "m.json").string();
  expect_refused(racer({"train", glob, "--model", "nn", "--out", out}), glob, "matches no file");
  expect_refused(racer({"train", runs_[0].string(), "--test-files", glob, "--model", "nn", "--out", out}), glob,
                 "matches no file");
  expect_refused(racer({"calibrate", runs_[0].string(), (dir_ / "absent.csv").string()}), "absent.csv", "no such file");

  // Mixed formats: a pair file and a 3-vehicle platoon file.
  const std::string platoon = std::string(RACER_TEST_FIXTURES) + "/data/platoon3_clean.csv";
  expect_refused(racer({"calibrate", runs_[0].string(), platoon}), "platoon3_clean.csv", "one format");

  // Mixed time steps: the same kind of file at 1 Hz.
  {
    const Trajectory fine = read_trajectory(runs_[1]);
    Trajectory coarse;
    coarse.dt = 1.0;
    for (std::size_t i = 0; i < fine.size(); i += 10) {
      coarse.t.push_back(static_cast<double>(coarse.t.size()));
      coarse.vl.push_back(fine.vl[i]);
      coarse.v.push_back(fine.v[i]);
      coarse.s.push_back(fine.s[i]);
    }
    const fs::path one_hz = dir_ / "one_hz.csv";
    write_file_atomically(one_hz, format_pair_csv(coarse), Overwrite::kNo);
    expect_refused(racer({"train", runs_[0].string(), one_hz.string(), "--model", "nn", "--out", out}, kTiny),
                   "one_hz.csv", "time step");
  }

  // A run too short to give a window in one of its splits (40 rows: 4 validation rows).
  {
    SynthOptions so;
    so.duration_s = 4;
    const fs::path shorty = dir_ / "short.csv";
    write_file_atomically(shorty, format_pair_csv(generate_synth(so).trajectory), Overwrite::kNo);
    expect_refused(racer({"train", runs_[0].string(), shorty.string(), "--model", "nn", "--out", out}, kTiny),
                   "short.csv", "too short");
  }

  // Every file held out: nothing left to train on (evaluate alone may do that).
  expect_refused(racer({"train", runs_[0].string(), "--test-files", runs_[0].string(), "--model", "nn", "--out", out}),
                 "--test-files", "leave at least one run");
  EXPECT_FALSE(fs::exists(out));
}

TEST_F(RunsCli, LeaveRunsOutCompareAndEvaluateReportEveryTestFileAndThePool) {
  const fs::path cmp = dir_ / "cmp";
  const std::string glob = (dir_ / "run*.csv").string();
  std::vector<std::string> args{"compare", glob, "--test-files", runs_[1].string(), runs_[2].string(),
                                "--out", cmp.string(), "--models", "ovrv,nn,racer-phys", "--seeds", "0",
                                "--certify-budget", "1"};
  const test::ProgramOutcome o = racer(args, kTiny);
  ASSERT_EQ(o.exit_code, 0) << o.err;
  const std::string md = slurp(cmp / "compare.md");
  EXPECT_NE(md.find("- split: leave runs out: every row of the test files `run1.csv` `run2.csv`"), std::string::npos) << md;
  EXPECT_NE(md.find("## Closed-loop spacing RMSE per test file"), std::string::npos) << md;
  EXPECT_NE(md.find("| model | run1 | run2 | pooled |"), std::string::npos) << md;
  const auto row = md.find("\n| racer-phys_seed0 | s ");
  ASSERT_NE(row, std::string::npos) << md;
  const std::string line = md.substr(row + 1, md.find('\n', row + 1) - row - 1);
  EXPECT_NE(line.find(" | P P P | P P P | proved | **yes** |"), std::string::npos) << line;

  const json doc = json::parse(slurp(cmp / "compare.json"));
  EXPECT_EQ(doc["split"]["protocol"], "leave-runs-out");
  ASSERT_EQ(doc["split"]["train"].size(), 1u);  // run0 alone trains (and validates)
  EXPECT_EQ(doc["split"]["test"][0]["rows"][0], 0);  // every row of a test file
  const std::size_t rows1 = read_trajectory(runs_[1]).size(), rows2 = read_trajectory(runs_[2]).size();
  EXPECT_EQ(doc["split"]["test"][1]["rows"][1], rows2);
  for (const json& r : doc["runs"]) {
    ASSERT_EQ(r["test_per_file"].size(), 2u) << r["id"];
    const std::size_t steps1 = r["test_per_file"][0]["cl_steps"], steps2 = r["test_per_file"][1]["cl_steps"];
    EXPECT_EQ(r["test"]["cl_steps"].get<std::size_t>(), steps1 + steps2);
    // Each file's closed loop: its first rows are the true history (10, or the model's window), then
    // every row is simulated.
    const std::size_t warmup = r["test"]["warmup_rows"];
    EXPECT_EQ(steps1, rows1 - warmup);
    EXPECT_EQ(steps2, rows2 - warmup);
    for (const json& f : r["test_per_file"]) EXPECT_TRUE(fs::exists(cmp / f["trace_file"].get<std::string>()));
  }
  // The same model files, evaluated on the same test files, give the same per-file figures.
  const test::ProgramOutcome e = racer({"evaluate", runs_[1].string(), runs_[2].string(), "--test-files",
                                        (dir_ / "run[12].csv").string(), "--model",
                                        (cmp / "models" / "racer-phys_seed0.json").string(), "--json", "-"});
  ASSERT_EQ(e.exit_code, 0) << e.err;
  const json ev = json::parse(e.out);
  ASSERT_EQ(ev["per_file"].size(), 2u);
  const json& run = doc["runs"][3];  // ovrv_accel, ovrv_trajectory, nn_seed0, racer-phys_seed0
  ASSERT_EQ(run["id"], "racer-phys_seed0");
  EXPECT_EQ(ev["per_file"][1]["cl_spacing_rmse"], run["test_per_file"][1]["cl_spacing_rmse"]);
  EXPECT_EQ(ev["result"]["cl_spacing_rmse"], run["test"]["cl_spacing_rmse"]);
  EXPECT_NE(e.err.find("pooled (all test rows)"), std::string::npos) << e.err;  // the table went to stderr

  // --envelope model over several test files. compare's files are defined everywhere (OVRV, and the
  // nets blended with the car's ACC law): fed the true state, said so, the same loop as without.
  for (const char* name : {"nn_seed0.json", "ovrv_trajectory.json", "racer-phys_seed0.json"}) {
    const fs::path model = cmp / "models" / name;
    const test::ProgramOutcome g = racer({"evaluate", runs_[1].string(), runs_[2].string(), "--test-files",
                                          (dir_ / "run[12].csv").string(), "--model", model.string(), "--envelope",
                                          "model", "--json", "-"});
    ASSERT_EQ(g.exit_code, 0) << g.err;
    const json gv = json::parse(g.out);
    EXPECT_FALSE(gv["result"].contains("envelope")) << name;
    EXPECT_NE(gv["result"].value("envelope_policy", "").find("defined everywhere"), std::string::npos) << name;
    EXPECT_NE(g.err.find("not applied"), std::string::npos) << g.err;
  }
  // A bare network (--no-blend) is fed through its file's envelope (the train rows of run0 alone),
  // every test file's loop, and the pooled counts are the files' counts together.
  const fs::path bare = dir_ / "bare_nn.json";
  const test::ProgramOutcome t = racer({"train", runs_[0].string(), runs_[1].string(), runs_[2].string(), "--test-files",
                                        (dir_ / "run[12].csv").string(), "--model", "nn", "--no-blend", "--out",
                                        bare.string()},
                                       kTiny);
  ASSERT_EQ(t.exit_code, 0) << t.err;
  const json meta = json::parse(slurp(bare))["meta"];
  ASSERT_TRUE(meta.contains("envelope"));
  ASSERT_FALSE(json::parse(slurp(bare)).contains("blend"));
  const test::ProgramOutcome g = racer({"evaluate", runs_[1].string(), runs_[2].string(), "--test-files",
                                        (dir_ / "run[12].csv").string(), "--model", bare.string(), "--envelope",
                                        "model", "--json", "-"});
  ASSERT_EQ(g.exit_code, 0) << g.err;
  const json gv = json::parse(g.out);
  ASSERT_EQ(gv["per_file"].size(), 2u);
  std::size_t clamped = 0, handover = 0;
  for (const json& f : gv["per_file"]) {
    EXPECT_TRUE(f["envelope"]["from_model"].get<bool>());
    EXPECT_EQ(f["envelope"]["s"], meta["envelope"]["s"]);
    clamped += f["envelope_clamped_steps"].get<std::size_t>();
    handover += f["envelope_handover_steps"].get<std::size_t>();
  }
  EXPECT_EQ(gv["result"]["envelope_clamped_steps"].get<std::size_t>(), clamped);
  EXPECT_EQ(gv["result"]["envelope_handover_steps"].get<std::size_t>(), handover);
  EXPECT_EQ(gv["result"]["envelope"]["v"], meta["envelope"]["v"]);
  EXPECT_NE(g.err.find("the model file's training envelope"), std::string::npos) << g.err;
}

TEST_F(RunsCli, ValidationRunsThatCannotWorkExitTwoNamingTheFileOrOption) {
  const std::string out = (dir_ / "m.json").string();
  const std::string r0 = runs_[0].string(), r1 = runs_[1].string(), r2 = runs_[2].string();
  // A run that is both a validation and a test file (named, also when reached through a glob).
  expect_refused(racer({"train", r0, r1, r2, "--test-files", r2, "--val-files", (dir_ / "run[12].csv").string(),
                        "--model", "nn", "--out", out}, kTiny),
                 "run2.csv", "also a test file");
  // Whole validation runs belong to leave-runs-out.
  expect_refused(racer({"train", r0, r1, "--val-files", r1, "--model", "nn", "--out", out}, kTiny), "--val-files",
                 "needs --test-files");
  // Nothing left to train on.
  expect_refused(racer({"compare", r0, r1, r2, "--test-files", r2, "--val-files", r0, r1, "--out",
                        (dir_ / "cmp").string(), "--models", "ovrv", "--seeds", "0"}),
                 "--val-files", "leave at least one run to train on");
  const std::string glob = (dir_ / "nomatch_*.csv").string();
  expect_refused(racer({"train", r0, r1, "--test-files", r1, "--val-files", glob, "--model", "nn", "--out", out}),
                 glob, "matches no file");
  // A validation run too short for one window.
  SynthOptions so;
  so.duration_s = 1;
  const fs::path shorty = dir_ / "short.csv";
  write_file_atomically(shorty, format_pair_csv(generate_synth(so).trajectory), Overwrite::kNo);
  expect_refused(racer({"train", r0, r1, "--test-files", r1, "--val-files", shorty.string(), "--model", "racer-phys",
                        "--out", out}, kTiny),
                 "short.csv", "too short");
  EXPECT_FALSE(fs::exists(out));
  EXPECT_FALSE(fs::exists(dir_ / "cmp" / "compare.md"));
}

TEST_F(RunsCli, ValidationRunsSelectTheModelAndTheReportsSaySo) {
  const std::string r0 = runs_[0].string(), r1 = runs_[1].string(), r2 = runs_[2].string();
  const fs::path model = dir_ / "phys.json";
  const test::ProgramOutcome t = racer({"train", r0, r1, "--test-files", r2, "--val-files", r1, "--model",
                                        "racer-phys", "--out", model.string()}, kTiny);
  ASSERT_EQ(t.exit_code, 0) << t.err;
  EXPECT_NE((t.out + t.err).find("3 files (1 held out for test, 1 for validation)"), std::string::npos) << t.out << t.err;
  const json meta = json::parse(slurp(model))["meta"];
  ASSERT_EQ(meta["data"]["files"].size(), 3u);
  EXPECT_EQ(meta["data"]["files"][0]["role"], "train");
  EXPECT_EQ(meta["data"]["files"][1]["role"], "validation");
  EXPECT_EQ(meta["data"]["files"][2]["role"], "test");
  // run0 trains on all its rows, run1 validates on all of its own.
  const std::size_t rows0 = read_trajectory(runs_[0]).size(), rows1 = read_trajectory(runs_[1]).size();
  const int h = meta["training"]["spec"]["seq_len"].get<int>() + 2;
  EXPECT_EQ(meta["training"]["windows"]["train"].get<std::size_t>(), rows0 - static_cast<std::size_t>(h) + 1 - 1);
  EXPECT_EQ(meta["training"]["windows"]["val"].get<std::size_t>(), rows1 - static_cast<std::size_t>(h) + 1 - 1);
  EXPECT_TRUE(meta["training"].contains("initial"));  // racer-phys's epoch 0, the physics alone

  const fs::path cmp = dir_ / "cmp";
  const test::ProgramOutcome c = racer({"compare", r0, r1, r2, "--test-files", r2, "--val-files", r1, "--out",
                                        cmp.string(), "--models", "ovrv,racer-phys", "--seeds", "0",
                                        "--certify-budget", "1"}, kTiny);
  ASSERT_EQ(c.exit_code, 0) << c.err;
  const std::string md = slurp(cmp / "compare.md");
  EXPECT_NE(md.find("every row of the validation files `run1.csv`"), std::string::npos) << md;
  EXPECT_NE(md.find("`run1.csv` (validation)"), std::string::npos) << md;
  EXPECT_NE(md.find("epoch 0, the calibrated OVRV alone, is a candidate"), std::string::npos) << md;
  const json doc = json::parse(slurp(cmp / "compare.json"));
  ASSERT_EQ(doc["split"]["val"].size(), 1u);
  EXPECT_EQ(doc["split"]["val"][0]["rows"], json::array({0, rows1}));
  ASSERT_EQ(doc["split"]["train"].size(), 1u);
  EXPECT_EQ(doc["split"]["train"][0]["rows"], json::array({0, rows0}));
}

}  // namespace
}  // namespace racer
