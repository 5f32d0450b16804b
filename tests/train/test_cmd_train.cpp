// `racer-train train` as a user runs it: Ctrl-C (a real SIGINT to the process) saves a checkpoint
// and exits non-zero, `--resume` finishes the run, and the result equals an uninterrupted run.
#include <gtest/gtest.h>

#include <csignal>
#include <filesystem>
#include <string>
#include <vector>

#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include "common/atomic_file.h"
#include <nlohmann/json.hpp>
#include "data/readers.h"
#include "runtime/model_file.h"
#include "train_fixtures.h"

namespace racer {
namespace {

namespace fs = std::filesystem;

const std::string kBinary = std::string(RACER_BINARY_DIR) + "/bin/racer-train";

struct Outcome {
  int exit_code = -1;
  std::string err;
};

// Runs racer-train with `args`; if interrupt_after is non-empty, sends `signal` (SIGINT: Ctrl-C)
// once that text has appeared on its stderr.
Outcome run(const std::vector<std::string>& args, const std::string& interrupt_after = "", int signal = SIGINT) {
  int pipefd[2];
  if (pipe(pipefd) != 0) return {};
  const pid_t pid = fork();
  if (pid == 0) {
    dup2(pipefd[1], STDERR_FILENO);
    const int devnull = open("/dev/null", O_WRONLY);
    dup2(devnull, STDOUT_FILENO);
    close(pipefd[0]);
    std::vector<char*> argv{const_cast<char*>(kBinary.c_str())};
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    execv(kBinary.c_str(), argv.data());
    _exit(127);
  }
  close(pipefd[1]);
  Outcome o;
  char buf[4096];
  bool sent = interrupt_after.empty();
  for (;;) {
    const ssize_t n = read(pipefd[0], buf, sizeof buf);
    if (n <= 0) break;
    o.err.append(buf, static_cast<std::size_t>(n));
    if (!sent && o.err.find(interrupt_after) != std::string::npos) {
      kill(pid, signal);
      sent = true;
    }
  }
  close(pipefd[0]);
  int status = 0;
  waitpid(pid, &status, 0);
  o.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  return o;
}

// A fresh folder with a small OVRV-driven run, and the arguments of a tiny training of `model` on it
// for `epochs` epochs (more arguments appended by with()).
struct TinyTraining {
  fs::path dir;
  std::vector<std::string> common;
  TinyTraining(const std::string& name, const std::string& model, int epochs)
      : dir(fs::temp_directory_path() / ("racer_cmd_train_" + name + "_" + std::to_string(getpid()))) {
    fs::remove_all(dir);
    fs::create_directories(dir);
    const fs::path csv = dir / "ovrv.csv";
    write_file_atomically(csv, format_pair_csv(test::ovrv_trajectory(3000)), Overwrite::kNo);
    common = {"train", csv.string(), "--model", model, "--layers", "1", "--hidden", "6", "--seq", "4", "--dense", "6",
              "--merge", "6", "--epochs", std::to_string(epochs), "--patience", "1000", "--threads", "1",
              "--progress-every", "1"};
  }
  ~TinyTraining() { fs::remove_all(dir); }
  std::vector<std::string> with(std::vector<std::string> extra) const {
    std::vector<std::string> a = common;
    a.insert(a.end(), extra.begin(), extra.end());
    return a;
  }
};

TEST(CmdTrain, CtrlCCheckpointsAndResumeMatchesAnUninterruptedRun) {
  if (!fs::exists(kBinary)) GTEST_SKIP() << "racer-train not built at " << kBinary;
  const TinyTraining tiny("ctrlc", "racer", 40);
  const fs::path& dir = tiny.dir;
  auto with = [&](std::vector<std::string> extra) { return tiny.with(std::move(extra)); };
  const fs::path straight = dir / "straight.json", resumed = dir / "resumed.json";
  const Outcome s = run(with({"--out", straight.string()}));
  ASSERT_EQ(s.exit_code, 0) << s.err;

  const Outcome stopped = run(with({"--out", resumed.string()}), "epoch 2/40");
  ASSERT_EQ(stopped.exit_code, 130) << stopped.err;
  EXPECT_NE(stopped.err.find("checkpoint saved"), std::string::npos) << stopped.err;
  EXPECT_FALSE(fs::exists(resumed));
  ASSERT_TRUE(fs::exists(resumed.string() + ".ckpt"));

  // Without --resume the checkpoint is not silently discarded.
  const Outcome refused = run(with({"--out", resumed.string()}));
  EXPECT_EQ(refused.exit_code, 2) << refused.err;
  EXPECT_NE(refused.err.find("--resume"), std::string::npos) << refused.err;

  const Outcome finished = run(with({"--out", resumed.string(), "--resume"}));
  ASSERT_EQ(finished.exit_code, 0) << finished.err;
  EXPECT_FALSE(fs::exists(resumed.string() + ".ckpt"));
  const LoadedModel a = load_model(straight), b = load_model(resumed);
  EXPECT_EQ(a.model->params_json(), b.model->params_json());
  EXPECT_EQ(a.meta["history"].size(), 40u);
  EXPECT_EQ(a.meta["metrics"], b.meta["metrics"]);

  // An existing model is never replaced without --force.
  const std::string before = read_file(straight);
  const Outcome again = run(with({"--out", straight.string(), "--seed", "1"}));
  EXPECT_EQ(again.exit_code, 2);
  EXPECT_EQ(read_file(straight), before);
}

// kill -9 mid-epoch (no handler runs): the checkpoint of the last finished epoch survives, and
// --resume from it gives the same model as an uninterrupted run.
TEST(CmdTrain, KilledMidEpochResumesFromTheLastEpochsCheckpointToTheSameModel) {
  if (!fs::exists(kBinary)) GTEST_SKIP() << "racer-train not built at " << kBinary;
  const TinyTraining tiny("kill", "racer-s", 12);
  const fs::path& dir = tiny.dir;
  auto with = [&](std::vector<std::string> extra) { return tiny.with(std::move(extra)); };
  const fs::path straight = dir / "straight.json", resumed = dir / "resumed.json";
  const Outcome s = run(with({"--out", straight.string()}));
  ASSERT_EQ(s.exit_code, 0) << s.err;
  EXPECT_FALSE(fs::exists(straight.string() + ".ckpt"));  // a finished run leaves none

  // The progress line of epoch 3 is printed after its checkpoint is written: the kill lands in epoch 4.
  const Outcome killed = run(with({"--out", resumed.string()}), "epoch 3/12", SIGKILL);
  ASSERT_EQ(killed.exit_code, 128 + SIGKILL) << killed.err;
  EXPECT_FALSE(fs::exists(resumed));
  ASSERT_TRUE(fs::exists(resumed.string() + ".ckpt"));
  const auto ckpt = nlohmann::json::parse(read_file(resumed.string() + ".ckpt"));
  // The kill landed after epoch 3's checkpoint and before epoch 4's (epoch 4 takes far longer than
  // reading a line): the checkpoint is at an epoch's end.
  EXPECT_GE(ckpt.at("state").at("epochs_done").get<int>(), 3);
  EXPECT_LT(ckpt.at("state").at("epochs_done").get<int>(), 12);
  EXPECT_EQ(ckpt.at("state").at("batches_done").get<int>(), 0);

  const Outcome finished = run(with({"--out", resumed.string(), "--resume"}));
  ASSERT_EQ(finished.exit_code, 0) << finished.err;
  EXPECT_FALSE(fs::exists(resumed.string() + ".ckpt"));
  const LoadedModel a = load_model(straight), b = load_model(resumed);
  EXPECT_EQ(a.model->params_json(), b.model->params_json());
  EXPECT_EQ(a.meta["history"].size(), 12u);
  EXPECT_EQ(b.meta["history"].size(), 12u);
  EXPECT_EQ(a.meta["metrics"], b.meta["metrics"]);
  nlohmann::json blend_a = a.meta["training"]["blend"], blend_b = b.meta["training"]["blend"];
  blend_a["physics"].erase("seconds");  // the calibration's wall time
  blend_b["physics"].erase("seconds");
  EXPECT_EQ(blend_a, blend_b);
  EXPECT_EQ(nlohmann::json::parse(read_file(straight))["blend"], nlohmann::json::parse(read_file(resumed))["blend"]);
}

// --precision: float by default, recorded in the model's metadata; anything else is refused.
TEST(CmdTrain, PrecisionOptionIsRecordedAndChecked) {
  if (!fs::exists(kBinary)) GTEST_SKIP() << "racer-train not built at " << kBinary;
  const fs::path dir = fs::temp_directory_path() / ("racer_cmd_train_prec_" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const fs::path csv = dir / "ovrv.csv";
  write_file_atomically(csv, format_pair_csv(test::ovrv_trajectory(1500)), Overwrite::kNo);
  const std::vector<std::string> common{"train", csv.string(), "--model", "nn", "--layers", "1", "--hidden", "4",
                                        "--seq", "3", "--dense", "4", "--merge", "4", "--epochs", "2"};
  auto with = [&](std::vector<std::string> extra) {
    std::vector<std::string> a = common;
    a.insert(a.end(), extra.begin(), extra.end());
    return a;
  };
  const fs::path f = dir / "f.json", d = dir / "d.json";
  ASSERT_EQ(run(with({"--out", f.string()})).exit_code, 0);
  ASSERT_EQ(run(with({"--out", d.string(), "--precision", "double"})).exit_code, 0);
  EXPECT_EQ(load_model(f).meta["training"]["precision"], "float");
  EXPECT_EQ(load_model(d).meta["training"]["precision"], "double");
  const Outcome bad = run(with({"--out", (dir / "x.json").string(), "--precision", "half"}));
  EXPECT_EQ(bad.exit_code, 2) << bad.err;
  EXPECT_NE(bad.err.find("--precision"), std::string::npos) << bad.err;
  fs::remove_all(dir);
}

}  // namespace
}  // namespace racer
