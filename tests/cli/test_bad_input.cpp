// Bad input to racer-train and racer-sumo, as a user runs them: a missing or unusable file, a value
// an option's validator rejects, an unknown option, a corrupt model: every case exits with status 2
// (the README's promise) and says on stderr what is wrong, naming the file or the option. Before,
// CLI11's own errors exited 104-109 and filesystem errors 1.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <unistd.h>

#include "common/atomic_file.h"
#include "common/run_program.h"
#include "data/readers.h"
#include "data/synth.h"
#include "models/ovrv.h"
#include "runtime/model_file.h"

namespace racer {
namespace {

namespace fs = std::filesystem;

const std::string kTrain = std::string(RACER_BINARY_DIR) + "/bin/racer-train";
const std::string kSumo = std::string(RACER_BINARY_DIR) + "/bin/racer-sumo";

struct BadCase {
  std::vector<std::string> args;
  std::string named;  // what stderr must name: the file or the option
};

class BadInput : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() / ("racer_bad_input_" + std::string(info->name()) + "_" + std::to_string(getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    SynthOptions so;
    so.duration_s = 60;
    data_ = p("data.csv");
    write_file_atomically(data_, format_pair_csv(generate_synth(so).trajectory), Overwrite::kNo);
    model_ = p("ovrv.json");
    save_model(model_, OvrvModel(OvrvParams{}), {}, Overwrite::kNo);
    std::ofstream(p("junk.json")) << "{\"format\": \"racer-model\", \"version\": 1, \"kind\": \"ovrv\"}\n";
    std::ofstream(p("plain_file")) << "not a folder\n";
    fs::create_directories(p("a_folder"));
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string p(const std::string& name) const { return (dir_ / name).string(); }

  // Each case: exit 2, "<tool>: error:" and the named file or option on stderr, nothing on stdout
  // but what the command printed before it failed.
  void expect_all_exit_two(const std::string& binary, const std::vector<BadCase>& cases) {
    const std::string tool = fs::path(binary).filename().string();
    for (const BadCase& c : cases) {
      std::string line;
      for (const auto& a : c.args) line += " " + a;
      const test::ProgramOutcome o = test::run_program(binary, c.args, dir_);
      EXPECT_EQ(o.exit_code, 2) << tool << line << "\n" << o.err;
      EXPECT_NE(o.err.find(tool + ": error: "), std::string::npos) << tool << line << "\n" << o.err;
      EXPECT_NE(o.err.find(c.named), std::string::npos) << tool << line << ": does not name " << c.named << "\n"
                                                          << o.err;
    }
  }

  fs::path dir_;
  std::string data_, model_;
};

TEST_F(BadInput, RacerTrainExitsTwoNamingTheFileOrOption) {
  ASSERT_TRUE(fs::exists(kTrain)) << kTrain;
  const std::string missing_csv = p("missing.csv"), missing_json = p("missing.json");
  expect_all_exit_two(
      kTrain,
      {
          // Files: missing (CLI11's ExistingFile), a folder where a file belongs, not a model file.
          {{"calibrate", missing_csv, "--model", "ovrv"}, missing_csv},
          {{"train", missing_csv, "--model", "racer", "--out", p("m.json")}, missing_csv},
          {{"evaluate", data_, "--model", missing_json}, missing_json},
          {{"certify", missing_json}, missing_json},
          {{"calibrate", p("a_folder"), "--model", "ovrv"}, p("a_folder")},
          {{"evaluate", data_, "--model", p("junk.json")}, p("junk.json")},
          {{"evaluate", p("junk.json"), "--model", model_}, p("junk.json")},
          // Outputs that cannot be written: a folder under a regular file.
          {{"synth", "--out", p("plain_file") + "/sub"}, p("plain_file")},
          {{"calibrate", data_, "--model", "ovrv", "--save-dir", p("plain_file")}, p("plain_file")},
          // Option values: CLI11's validators (set, range, conversion), then the commands' own checks.
          {{"calibrate", data_, "--model", "bogus"}, "--model"},
          {{"evaluate", data_, "--model", model_, "--integrator", "rk4"}, "--integrator"},
          {{"synth", "--out", p("s"), "--duration", "-5"}, "--duration"},
          {{"train", data_, "--model", "racer", "--out", p("m.json"), "--epochs", "abc"}, "--epochs"},
          {{"train", data_, "--model", "racer", "--out", p("m.json"), "--epochs", "0"}, "--epochs: must be >= 1"},
          {{"evaluate", data_, "--model", model_, "--envelope", "clamp"}, "--envelope"},
          {{"train", data_, "--model", "racer-phys", "--out", p("m.json"), "--correction-bound", "-1"},
           "--correction-bound"},
          {{"train", data_, "--model", "nn", "--out", p("m.json"), "--correction-bound", "1"},
           "--correction-bound: applies to --model racer-phys only"},
          {{"train", data_, "--model", "racer-phys", "--out", p("m.json"), "--equilibrium-weight", "-0.5"},
           "--equilibrium-weight"},
          {{"train", data_, "--model", "racer-m", "--out", p("m.json"), "--equilibrium-weight", "1"},
           "--equilibrium-weight: applies to --model racer-phys only"},
          // Several runs: a glob that matches nothing names it, as data or as --test-files.
          {{"evaluate", p("nomatch_*.csv"), "--model", model_}, p("nomatch_*.csv")},
          {{"evaluate", data_, "--test-files", p("nomatch_*.csv"), "--model", model_}, p("nomatch_*.csv")},
          {{"certify", model_, "--box", "s=5:1"}, "--box"},
          {{"certify", model_, "--budget", "-1"}, "--budget"},
          // Usage: an unknown option, a missing argument, no command at all.
          {{"calibrate", data_, "--model", "ovrv", "--bogus"}, "--bogus"},
          {{"calibrate", "--model", "ovrv"}, "data"},
          {{}, "subcommand"},
      });
  EXPECT_FALSE(fs::exists(p("m.json")));
  EXPECT_FALSE(fs::exists(p("s")));
  // Asking for help or the version is not an error.
  for (const std::vector<std::string>& args : {std::vector<std::string>{"--help"}, {"--version"}, {"train", "--help"}}) {
    EXPECT_EQ(test::run_program(kTrain, args, dir_).exit_code, 0) << args.front();
  }
}

TEST_F(BadInput, UnreadableDataFileExitsTwoNamingIt) {
  if (::geteuid() == 0) GTEST_SKIP() << "running as root: a mode-000 file is still readable";
  const std::string locked = p("locked.csv");
  fs::copy_file(data_, locked);
  fs::permissions(locked, fs::perms::none);
  expect_all_exit_two(kTrain, {{{"calibrate", locked, "--model", "ovrv"}, locked}});
}

TEST_F(BadInput, RacerSumoExitsTwoNamingTheFileOrOption) {
  if (!fs::exists(kSumo)) GTEST_SKIP() << "racer-sumo not built (RACER_WITH_SUMO=OFF)";
  const std::string missing_json = p("missing.json"), missing_csv = p("missing.csv");
  expect_all_exit_two(
      kSumo,
      {
          {{"platoon", "--model", missing_json, "--out", p("run")}, missing_json},
          {{"platoon", "--model", p("junk.json"), "--out", p("run")}, p("junk.json")},
          {{"platoon", "--model", model_, "--out", p("run"), "--leader", missing_csv}, missing_csv},
          {{"platoon", "--model", model_, "--out", p("run"), "--leader", p("junk.json")}, p("junk.json")},
          {{"platoon", "--model", model_, "--out", p("run"), "--vehicles", "0"}, "--vehicles"},
          {{"platoon", "--model", model_, "--out", p("run"), "--backend", "traci"}, "--backend"},
          {{"ring", "--model", model_, "--out", p("run"), "--length", "-5"}, "--length"},
          {{"ring", "--model", model_}, "--out"},
          // A sweep checks its model files before it starts any run.
          {{"sweep", "--model", "x=" + missing_json, "--out", p("sweep"), "--dry-run"}, missing_json},
          {{"sweep", "--model", p("junk.json"), "--out", p("sweep"), "--dry-run"}, p("junk.json")},
          {{"sweep", "--model", model_, "--out", p("plain_file") + "/sweep", "--dry-run"}, p("plain_file")},
      });
  EXPECT_FALSE(fs::exists(p("run")));
  EXPECT_FALSE(fs::exists(p("sweep")));
  EXPECT_EQ(test::run_program(kSumo, {"--help"}, dir_).exit_code, 0);
}

}  // namespace
}  // namespace racer
