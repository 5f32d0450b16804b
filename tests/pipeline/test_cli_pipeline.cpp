// The foundation pipeline through the racer-train executable, as a user runs it:
// synth -> calibrate (both objectives, models saved) -> evaluate (closed loop, trace), the exit
// codes, the JSON on stdout with --json -, and the rule that an existing output is never replaced
// without --force.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include "common/run_program.h"

namespace {

namespace fs = std::filesystem;

const std::string kBinary = std::string(RACER_BINARY_DIR) + "/bin/racer-train";

using Outcome = racer::test::ProgramOutcome;
using racer::test::slurp;

class CliPipeline : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("racer_cli_" + std::to_string(getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  Outcome racer(const std::vector<std::string>& args) { return racer::test::run_program(kBinary, args, dir_); }
  // A short synthetic track (300 s = 3000 rows) keeps every test here to a few seconds.
  fs::path synth() {
    const Outcome o = racer({"synth", "--out", (dir_ / "data").string(), "--duration", "300", "--setting", "min"});
    EXPECT_EQ(o.exit_code, 0) << o.err;
    return dir_ / "data" / "synth_min_gap.csv";
  }
  fs::path dir_;
};

TEST_F(CliPipeline, SynthCalibrateEvaluateEndToEnd) {
  const fs::path data = synth();
  ASSERT_TRUE(fs::exists(data));

  const fs::path models = dir_ / "models", cal = dir_ / "cal.json";
  Outcome o = racer({"calibrate", data.string(), "--model", "ovrv", "--objective", "both", "--save-dir",
                     models.string(), "--json", cal.string()});
  ASSERT_EQ(o.exit_code, 0) << o.err;
  EXPECT_NE(o.out.find("trajectory"), std::string::npos) << "the table names both objectives:\n" << o.out;
  const auto doc = nlohmann::json::parse(slurp(cal));
  ASSERT_EQ(doc.at("results").size(), 2u);
  double cl_train_spacing[2] = {0, 0};
  for (const auto& r : doc.at("results")) {
    const auto& params = r.at("calibration").at("params");
    for (const char* p : {"k1", "k2", "eta", "tau"}) EXPECT_TRUE(std::isfinite(params.at(p).get<double>())) << p;
    const int which = r.at("calibration").at("objective") == "trajectory" ? 1 : 0;
    cl_train_spacing[which] = r.at("metrics").at("train").at("cl_spacing_rmse").get<double>();
    EXPECT_TRUE(std::isfinite(r.at("metrics").at("test").at("cl_spacing_rmse").get<double>()));
  }
  // The trajectory objective minimises exactly this number; the acceleration objective does not.
  EXPECT_LE(cl_train_spacing[1], cl_train_spacing[0] + 1e-9);
  ASSERT_TRUE(fs::exists(models / "ovrv_trajectory.json"));

  const fs::path trace = dir_ / "trace.csv";
  o = racer({"evaluate", data.string(), "--model", (models / "ovrv_trajectory.json").string(), "--trace",
             trace.string(), "--json", "-"});
  ASSERT_EQ(o.exit_code, 0) << o.err;
  // --json -: stdout is the JSON document alone, the table went to stderr.
  const auto ev = nlohmann::json::parse(o.out);
  EXPECT_EQ(ev.at("command"), "evaluate");
  EXPECT_FALSE(ev.at("result").at("crash").get<bool>());
  EXPECT_GT(ev.at("result").at("cl_steps").get<int>(), 200);
  EXPECT_NE(o.err.find("closed-loop spacing RMSE"), std::string::npos) << o.err;
  // 10% of 3000 rows is the test split: a header plus one trace row per test row.
  const std::string t = slurp(trace);
  EXPECT_EQ(std::count(t.begin(), t.end(), '\n'), 301) << t.substr(0, 200);
  EXPECT_FALSE(ev.at("result").contains("envelope"));  // the paper's protocol by default

  // --envelope model: a law is defined everywhere, so it is fed the true state (as racer-sumo feeds
  // it) and the result says the policy was not needed.
  const auto model_doc = nlohmann::json::parse(slurp(models / "ovrv_trajectory.json"));
  ASSERT_TRUE(model_doc.at("meta").contains("envelope"));
  o = racer({"evaluate", data.string(), "--model", (models / "ovrv_trajectory.json").string(), "--envelope", "model",
             "--json", "-"});
  ASSERT_EQ(o.exit_code, 0) << o.err;
  const auto env = nlohmann::json::parse(o.out).at("result");
  EXPECT_FALSE(env.contains("envelope"));
  EXPECT_NE(env.at("envelope_policy").get<std::string>().find("defined everywhere"), std::string::npos);
  EXPECT_EQ(env.at("cl_spacing_rmse"), ev.at("result").at("cl_spacing_rmse"));  // the same loop as without
  EXPECT_NE(o.err.find("not applied"), std::string::npos) << o.err;
}

TEST_F(CliPipeline, NeverOverwritesWithoutForce) {
  const fs::path data = synth();
  const fs::path cal = dir_ / "cal.json";
  { std::ofstream(cal) << "my precious results\n"; }
  Outcome o = racer({"calibrate", data.string(), "--model", "ovrv", "--objective", "accel", "--json", cal.string()});
  EXPECT_NE(o.exit_code, 0);
  EXPECT_NE(o.err.find(cal.string()), std::string::npos) << o.err;
  EXPECT_NE(o.err.find("--force"), std::string::npos) << o.err;
  EXPECT_EQ(slurp(cal), "my precious results\n");
  // Also the synth files: running synth again on the same folder is refused.
  o = racer({"synth", "--out", (dir_ / "data").string(), "--duration", "300", "--setting", "min"});
  EXPECT_NE(o.exit_code, 0);
  o = racer({"calibrate", data.string(), "--model", "ovrv", "--objective", "accel", "--json", cal.string(), "--force"});
  EXPECT_EQ(o.exit_code, 0) << o.err;
  EXPECT_TRUE(nlohmann::json::accept(slurp(cal)));
}

TEST_F(CliPipeline, BadFileIsExitTwoWithFileLineAndColumn) {
  const fs::path bad = dir_ / "bad.csv";
  {
    std::ofstream f(bad);
    f << "time_s,lead_speed_mps,follower_speed_mps,spacing_m\n";
    for (int i = 0; i < 50; ++i) f << i * 0.1 << ",20,20," << (i == 17 ? "abc" : "30") << "\n";
  }
  const Outcome o = racer({"calibrate", bad.string(), "--model", "ovrv"});
  EXPECT_EQ(o.exit_code, 2) << o.err;
  EXPECT_NE(o.err.find("bad.csv"), std::string::npos) << o.err;
  EXPECT_NE(o.err.find("19"), std::string::npos) << "line 19 (header is line 1): " << o.err;
  EXPECT_NE(o.err.find("spacing_m"), std::string::npos) << o.err;
}

TEST_F(CliPipeline, ModelFileThatIsNotAModelIsExitTwo) {
  const fs::path data = synth();
  const fs::path junk = dir_ / "junk.json";
  { std::ofstream(junk) << "{\"format\": \"racer-model\", \"version\": 1, \"kind\": \"ovrv\"}\n"; }
  const Outcome o = racer({"evaluate", data.string(), "--model", junk.string()});
  EXPECT_EQ(o.exit_code, 2) << o.err;
  EXPECT_NE(o.err.find("junk.json"), std::string::npos) << o.err;
}

TEST_F(CliPipeline, LossOptionsAModelDoesNotReadAreRefusedNotIgnored) {
  const fs::path data = synth();
  struct Case {
    std::vector<std::string> args;
    const char* option;
  };
  const Case cases[] = {{{"--model", "racer-mi", "--lambda", "1,1,1"}, "--lambda"},
                        {{"--model", "nn", "--lambda", "0,0,0"}, "--lambda"},
                        {{"--model", "racer", "--alpha", "0.5"}, "--alpha"},
                        {{"--model", "racer-m", "--rdc-derivative", "total"}, "--rdc-derivative"},
                        {{"--model", "racer-mi", "--rdc-derivative", "window"}, "--rdc-derivative"},
                        {{"--model", "racer-m", "--stream-steps", "50"}, "--stream-steps"},
                        {{"--model", "nn", "--stream-batch", "4"}, "--stream-steps"}};
  for (const Case& c : cases) {
    std::vector<std::string> args{"train", data.string(), "--out", (dir_ / "m.json").string()};
    args.insert(args.end(), c.args.begin(), c.args.end());
    const Outcome o = racer(args);
    EXPECT_EQ(o.exit_code, 2) << c.args[1] << " " << c.option << ": " << o.err;
    EXPECT_NE(o.err.find(c.option), std::string::npos) << o.err;
    EXPECT_NE(o.err.find(c.args[1]), std::string::npos) << "names the model: " << o.err;
    EXPECT_FALSE(fs::exists(dir_ / "m.json"));
  }
}

TEST_F(CliPipeline, HelpNamesEveryStage) {
  const Outcome o = racer({"--help"});
  EXPECT_EQ(o.exit_code, 0);
  for (const char* sub : {"synth", "calibrate", "train", "evaluate"})
    EXPECT_NE(o.out.find(sub), std::string::npos) << sub << "\n" << o.out;
}

}  // namespace
