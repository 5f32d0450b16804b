// `racer-train catalog` as a user runs it, on two synthetic cars (a folder each, --group folder)
// with tiny networks: every car gets its comparison and catalogue entry, held-out runs never reach
// training, a finished catalogue is never redone without --resume, a resumed one keeps what it had,
// a kill -9 mid-training resumes to the same models, and --dry-run prints one command per car.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <csignal>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include <sys/wait.h>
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

const std::string kBinary = std::string(RACER_BINARY_DIR) + "/bin/racer-train";

json read_json(const fs::path& p) { return json::parse(test::slurp(p)); }

class CatalogTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!fs::exists(kBinary)) GTEST_SKIP() << "racer-train not built at " << kBinary;
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() / ("racer_catalog_" + std::string(info->name()) + "_" + std::to_string(getpid()));
    fs::remove_all(dir_);
    // carA: 3 runs (run3 tests, the tail of run1 and run2 validates); carB: 2 runs (run2 tests).
    std::uint64_t seed = 1;
    for (const auto& [car, runs] : std::vector<std::pair<std::string, int>>{{"carA", 3}, {"carB", 2}}) {
      fs::create_directories(dir_ / "data" / car);
      for (int r = 1; r <= runs; ++r) {
        SynthOptions so;
        so.duration_s = 120;
        so.seed = seed++;
        write_file_atomically(dir_ / "data" / car / ("run" + std::to_string(r) + ".csv"),
                              format_pair_csv(generate_synth(so).trajectory), Overwrite::kNo);
      }
    }
  }
  void TearDown() override {
    if (!dir_.empty()) fs::remove_all(dir_);
  }

  std::vector<std::string> args(const fs::path& out, std::vector<std::string> extra = {}, int epochs = 2) const {
    std::vector<std::string> a{"catalog", (dir_ / "data" / "carA").string(), (dir_ / "data" / "carB").string(),
                               "--group", "folder", "--out", out.string(), "--kinds", "racer-s", "--seeds", "0,1",
                               "--layers", "1", "--hidden", "6", "--seq", "4", "--dense", "6", "--merge", "6",
                               "--epochs", std::to_string(epochs), "--patience", "1000", "--threads", "1",
                               "--certify-budget", "0.5"};
    a.insert(a.end(), extra.begin(), extra.end());
    return a;
  }
  test::ProgramOutcome run(const std::vector<std::string>& a) const { return test::run_program(kBinary, a, dir_); }

  fs::path dir_;
};

TEST_F(CatalogTest, EveryCarGetsItsEntryHeldOutRunsNeverTrainAndAFinishedCatalogueResumes) {
  const fs::path out = dir_ / "cat";
  const auto first = run(args(out));
  ASSERT_EQ(first.exit_code, 0) << first.err;
  const json cat = read_json(out / "catalog.json");
  EXPECT_EQ(cat["format"], "racer-catalog");
  ASSERT_EQ(cat["cars"].size(), 2u);
  ASSERT_EQ(cat["groups"].size(), 2u);
  EXPECT_TRUE(cat["complete"].get<bool>());
  EXPECT_TRUE(fs::exists(out / "catalog.md"));
  for (const json& car : cat["cars"]) {
    const std::string id = car["id"];
    const std::string test_run = id == "carA" ? "run3" : "run2";
    EXPECT_EQ(car["runs"]["test"], json::array({test_run})) << id;
    EXPECT_TRUE(car["runs"]["validation"].empty()) << id;  // fewer than 3 runs left: tail validation
    ASSERT_TRUE(car["physics"].contains("acc")) << id;
    ASSERT_TRUE(car["physics"].contains("ovrv")) << id;
    ASSERT_EQ(car["models"].size(), 2u) << id;
    int selected = 0;
    for (const json& m : car["models"]) {
      selected += m["selected"].get<bool>() ? 1 : 0;
      EXPECT_EQ(m["kind"], "racer-s");
      EXPECT_TRUE(m["validation_score"].is_number()) << m.dump();
      EXPECT_TRUE(m["heldout"]["cl_spacing_rmse"].is_number()) << m.dump();
      EXPECT_NE(m["certificate"]["verdict"], "not_run");
      // The held-out run reaches neither training nor the normalisation: the model file says which
      // role every file had, and the test file's is "test".
      const json meta = read_json(out / m["file"].get<std::string>())["meta"];
      for (const json& f : meta["data"]["files"]) {
        const std::string stem = fs::path(f["source"].get<std::string>()).stem().string();
        EXPECT_EQ(f["role"], stem == test_run ? "test" : "train") << id << " " << f.dump();
      }
    }
    EXPECT_EQ(selected, 1) << id;
    // The recommendation is a file that exists, as the fleet reads it.
    ASSERT_TRUE(car["recommended"].is_object()) << id;
    EXPECT_TRUE(fs::exists(out / car["recommended"]["file"].get<std::string>())) << car["recommended"].dump();
  }

  // A finished catalogue is not redone, nor replaced, without being asked.
  const std::string before = test::slurp(out / "catalog.json");
  const auto again = run(args(out));
  EXPECT_EQ(again.exit_code, 2);
  EXPECT_NE(again.err.find("--resume"), std::string::npos) << again.err;
  EXPECT_EQ(test::slurp(out / "catalog.json"), before);
  // Other settings in the same folder are refused, naming the setting.
  const auto other = run(args(out, {"--resume"}, 3));
  EXPECT_EQ(other.exit_code, 2);
  EXPECT_NE(other.err.find("settings.max_epochs"), std::string::npos) << other.err;
  // --resume keeps every car and writes the same entries.
  const auto resumed = run(args(out, {"--resume"}));
  ASSERT_EQ(resumed.exit_code, 0) << resumed.err;
  EXPECT_NE(resumed.err.find("already finished"), std::string::npos) << resumed.err;
  EXPECT_EQ(read_json(out / "catalog.json")["cars"], cat["cars"]);

  // More seeds (or kinds) continue the catalogue: the finished models are kept, the new ones trained.
  std::vector<std::string> more = args(out, {"--resume"});
  *std::find(more.begin(), more.end(), "0,1") = "0,1,2";
  const auto grown = run(more);
  ASSERT_EQ(grown.exit_code, 0) << grown.err;
  const json big = read_json(out / "catalog.json");
  for (std::size_t c = 0; c < big["cars"].size(); ++c) {
    ASSERT_EQ(big["cars"][c]["models"].size(), 3u);
    // The same models (compare reuses the files; it re-judges and re-certifies them, so only the
    // certificate's time may differ; which seed is selected may move to the new one).
    for (std::size_t m = 0; m < 2; ++m) {
      const json &now = big["cars"][c]["models"][m], &was = cat["cars"][c]["models"][m];
      for (const char* k : {"file", "seed", "validation_score", "heldout", "epochs", "best_epoch"}) EXPECT_EQ(now[k], was[k]) << k;
      EXPECT_EQ(now["certificate"]["verdict"], was["certificate"]["verdict"]);
    }
  }

  // --dry-run: one command per car, each a catalogue of that car alone (--only).
  const auto dry = run(args(dir_ / "dry", {"--dry-run"}));
  ASSERT_EQ(dry.exit_code, 0) << dry.err;
  EXPECT_NE(dry.out.find("--only carA\n"), std::string::npos) << dry.out;
  EXPECT_NE(dry.out.find("--only carB\n"), std::string::npos) << dry.out;
  EXPECT_FALSE(fs::exists(dir_ / "dry"));  // a dry run writes nothing
}

// Kinds may grow, also to racer-s, whose stream settings a comparison without it did not record;
// without certification the recommendation is the car's ACC law, and says why.
TEST_F(CatalogTest, KindsGrowToRacerSAndWithoutCertificationTheLawIsRecommended) {
  const fs::path out = dir_ / "cat";
  auto with_kinds = [&](const std::string& kinds, std::vector<std::string> extra) {
    std::vector<std::string> a = args(out, std::move(extra));
    *std::find(a.begin(), a.end(), "racer-s") = kinds;
    a.insert(a.end(), {"--recommend", "nn"});
    *std::find(a.begin(), a.end(), "0.5") = "0";  // --certify-budget 0
    return a;
  };
  const auto first = run(with_kinds("nn", {}));
  ASSERT_EQ(first.exit_code, 0) << first.err;
  const auto grown = run(with_kinds("nn,racer-s", {"--resume"}));
  ASSERT_EQ(grown.exit_code, 0) << grown.err;
  const json cat = read_json(out / "catalog.json");
  for (const json& car : cat["cars"]) {
    EXPECT_EQ(car["models"].size(), 4u) << car["id"];
    const json& rec = car["recommended"];
    EXPECT_EQ(rec["kind"], "acc");
    EXPECT_FALSE(rec["certified"].get<bool>());
    EXPECT_TRUE(rec["rational_by_construction"].get<bool>());
    EXPECT_NE(rec["reason"].get<std::string>().find("not run"), std::string::npos) << rec.dump();
  }
}

// A bad shared setting is refused before the folder is made (it would fail every car).
TEST_F(CatalogTest, BadSettingsAreRefusedBeforeAnyFolderIsMade) {
  for (const auto& [opt, value] : std::vector<std::pair<std::string, std::string>>{
           {"--threads", "-1"}, {"--epochs", "0"}, {"--lr", "-1"}, {"--hidden", "0"}}) {
    std::vector<std::string> a = args(dir_ / "bad");
    const auto at = std::find(a.begin(), a.end(), opt);
    if (at == a.end()) {
      a.insert(a.end(), {opt, value});
    } else {
      *(at + 1) = value;
    }
    const auto r = run(a);
    EXPECT_EQ(r.exit_code, 2) << opt << " " << value << "\n" << r.err;
    EXPECT_NE(r.err.find(opt), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(dir_ / "bad")) << opt;
  }
}

// The --dry-run workflow: one process per car started at once on a new folder, then --resume
// writes the catalogue.
TEST_F(CatalogTest, OneProcessPerCarAtOnceThenResumeWritesTheCatalogue) {
  const fs::path out = dir_ / "cat";
  std::vector<pid_t> pids;
  for (const char* car : {"carA", "carB"}) {
    pids.push_back(test::start_program(kBinary, args(out, {"--only", car}), "/dev/null", "/dev/null"));
  }
  for (pid_t pid : pids) {
    int status = 0;
    waitpid(pid, &status, 0);
    EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << status;
  }
  EXPECT_FALSE(fs::exists(out / "catalog.json"));
  const auto r = run(args(out, {"--resume"}));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(read_json(out / "catalog.json")["cars"].size(), 2u);
}

// A car whose training cannot run (runs too short for a stream) does not hold the others back: the
// catalogue of the rest is written, marked incomplete with the failed car and its error, exit 1.
TEST_F(CatalogTest, AFailedCarIsListedAndTheRestIsWritten) {
  fs::create_directories(dir_ / "data" / "carC");
  for (int r = 1; r <= 2; ++r) {
    SynthOptions so;
    so.duration_s = 6;
    so.seed = 100 + static_cast<std::uint64_t>(r);
    write_file_atomically(dir_ / "data" / "carC" / ("run" + std::to_string(r) + ".csv"),
                          format_pair_csv(generate_synth(so).trajectory), Overwrite::kNo);
  }
  const fs::path out = dir_ / "cat";
  std::vector<std::string> a = args(out);
  a.insert(a.begin() + 3, (dir_ / "data" / "carC").string());
  const auto r = run(a);
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("carC failed"), std::string::npos) << r.err;
  const json cat = read_json(out / "catalog.json");
  EXPECT_FALSE(cat["complete"].get<bool>());
  ASSERT_EQ(cat["failed"].size(), 1u);
  EXPECT_EQ(cat["failed"][0]["id"], "carC");
  EXPECT_FALSE(cat["failed"][0]["error"].get<std::string>().empty());
  EXPECT_EQ(cat["cars"].size(), 2u);
  EXPECT_NE(test::slurp(out / "catalog.md").find("**Failed:** carC"), std::string::npos);
}

// Starts racer-train with `a` and kills it (SIGKILL: no handler runs) as soon as a training
// checkpoint exists under `watch`; returns its exit status.
int run_and_kill_at_first_checkpoint(const std::vector<std::string>& a, const fs::path& watch, const fs::path& scratch) {
  const pid_t pid = test::start_program(kBinary, a, scratch / "killed.txt", scratch / "killed.txt");
  int status = 0;
  for (;;) {
    if (waitpid(pid, &status, WNOHANG) == pid) return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    std::error_code ec;
    bool found = false;
    if (fs::exists(watch / "groups", ec)) {
      for (const auto& e : fs::recursive_directory_iterator(watch / "groups", ec)) {
        if (e.path().extension() == ".ckpt") found = true;
      }
    }
    if (found) {
      kill(pid, SIGKILL);
      waitpid(pid, &status, 0);
      return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
}

TEST_F(CatalogTest, KilledMidTrainingResumesToTheSameModels) {
  const fs::path straight = dir_ / "straight", killed = dir_ / "killed";
  const int epochs = 25;
  const auto s = run(args(straight, {}, epochs));
  ASSERT_EQ(s.exit_code, 0) << s.err;
  ASSERT_EQ(run_and_kill_at_first_checkpoint(args(killed, {}, epochs), killed, dir_), 128 + SIGKILL)
      << test::slurp(dir_ / "killed.txt");
  EXPECT_FALSE(fs::exists(killed / "catalog.json"));
  const auto r = run(args(killed, {"--resume"}, epochs));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json a = read_json(straight / "catalog.json"), b = read_json(killed / "catalog.json");
  ASSERT_EQ(a["cars"].size(), b["cars"].size());
  for (std::size_t c = 0; c < a["cars"].size(); ++c) {
    const json &ca = a["cars"][c], &cb = b["cars"][c];
    EXPECT_EQ(ca["recommended"], cb["recommended"]);
    ASSERT_EQ(ca["models"].size(), cb["models"].size());
    for (std::size_t m = 0; m < ca["models"].size(); ++m) {
      EXPECT_EQ(ca["models"][m]["validation_score"], cb["models"][m]["validation_score"]);
      EXPECT_EQ(ca["models"][m]["heldout"], cb["models"][m]["heldout"]);
      const std::string file = ca["models"][m]["file"];
      EXPECT_EQ(read_json(straight / file)["params"], read_json(killed / file)["params"]) << file;
    }
  }
}

}  // namespace
}  // namespace racer
