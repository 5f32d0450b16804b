// Watching a run in sumo-gui (issue 18), on an X server of the test's own (Xvfb): the run starts
// without a click, the window closes at the end (or stays open until closed, with the results read
// only then), and SUMO's outputs are read only once SUMO has closed them.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <fstream>
#include <thread>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "common/error.h"
#include "runtime/model_file.h"
#include "sim/process.h"
#include "sim/session.h"
#include "sumo_test_util.h"

namespace racer::sumo {
namespace {

using test::ScratchDir;
namespace fs = std::filesystem;

std::string read_text(const fs::path& p) {
  std::ifstream in(p);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// Processes whose command line mentions `needle` (e.g. a scratch folder only this test uses).
int processes_mentioning(const std::string& program, const std::string& needle) {
  int n = 0;
  for (const auto& e : fs::directory_iterator("/proc")) {
    const std::string cmdline = read_text(e.path() / "cmdline");  // NUL-separated; empty for zombies
    if (cmdline.find(program) != std::string::npos && cmdline.find(needle) != std::string::npos) ++n;
  }
  return n;
}

// The pid of `parent`'s child named `comm`, or -1.
int child_named(int parent, const std::string& comm) {
  for (const auto& e : fs::directory_iterator("/proc")) {
    std::ifstream in(e.path() / "stat");
    std::string pid, name, state, ppid;
    if (in >> pid >> name >> state >> ppid && ppid == std::to_string(parent) && name == "(" + comm + ")") {
      return std::stoi(pid);
    }
  }
  return -1;
}

// An X server for sumo-gui. Xvfb picks a free display itself and writes its number to fd 3 once it
// accepts clients (-displayfd), so tests running in parallel never race for a display number (as
// xvfb-run -a can), and the test never opens windows on the developer's screen.
class VirtualDisplay {
 public:
  VirtualDisplay(const fs::path& xvfb, const fs::path& dir) {
    const auto number_file = dir / "display";
    // sh only to point fd 3 at the file; exec, so the child (stopped by ChildProcess) is Xvfb itself.
    server_ = ChildProcess({"/bin/sh", "-c", "exec \"$0\" -displayfd 3 -nolisten tcp -screen 0 1280x1024x24 3>\"$1\"",
                            xvfb.string(), number_file.string()},
                           dir / "xvfb.log");
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    while (std::chrono::steady_clock::now() < deadline && server_.alive()) {
      const std::string text = read_text(number_file);
      if (!text.empty() && text.back() == '\n') {
        display_ = ":" + text.substr(0, text.size() - 1);
        return;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    log_ = read_text(dir / "xvfb.log");
  }
  bool ok() const { return !display_.empty(); }
  const std::string& display() const { return display_; }
  const std::string& log() const { return log_; }

 private:
  ChildProcess server_;
  std::string display_, log_;
};

class SumoGui : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto gui = find_executable("sumo-gui");
    const auto xvfb = find_executable("Xvfb");
    if (!gui) GTEST_SKIP() << "sumo-gui not found on PATH (Debian package sumo): the sumo-gui tests are skipped";
    if (!xvfb) GTEST_SKIP() << "Xvfb not found on PATH (Debian package xvfb): the sumo-gui tests are skipped";
    display_ = std::make_unique<VirtualDisplay>(*xvfb, dir_.path());
    ASSERT_TRUE(display_->ok()) << "Xvfb did not start:\n" << display_->log();
    // OVRV with a negative standstill gap: every follower runs into its leader, so the collision
    // output has five events to be read whole, not just its header.
    model_ = dir_.path() / "crashing.json";
    save_model(model_, OvrvModel(OvrvParams{0.1, 0.8, -6.0, 0.2}), nlohmann::json::object(), Overwrite::kYes);
  }

  // racer-sumo platoon over libtraci with `extra` options; its stdout+stderr go to <out>.log.
  std::vector<std::string> platoon_argv(const fs::path& out, const std::vector<std::string>& extra) const {
    std::vector<std::string> argv{RACER_SUMO_CLI, "platoon", "--model", model_.string(), "--vehicles", "5",
                                  "--leader", "dip", "--start", "5", "--duration", "40", "--seed", "7",
                                  "--backend", "libtraci", "--out", out.string()};
    argv.insert(argv.end(), extra.begin(), extra.end());
    return argv;
  }
  // Runs it to the end on the virtual display (bounded by `timeout`, so a run waiting for a click
  // fails instead of hanging) and returns its exit status.
  int run_platoon_cli(const fs::path& out, const std::vector<std::string>& extra) const {
    std::string cmd = "DISPLAY=" + display_->display() + " timeout 120";
    for (const auto& a : platoon_argv(out, extra)) cmd += " '" + a + "'";
    const int status = std::system((cmd + " > '" + out.string() + ".log' 2>&1").c_str());
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  }
  static nlohmann::json metrics_without_timing(const fs::path& out) {
    auto m = nlohmann::json::parse(read_text(out / "metrics.json"));
    m.erase("wall_time_s");
    m.erase("steps_per_s");
    m.erase("controller_seconds");
    return m;
  }

  ScratchDir dir_;
  std::unique_ptr<VirtualDisplay> display_;
  fs::path model_;
};

// The acceptance: no click, exit 0, the same metrics as sumo, no sumo-gui left behind.
TEST_F(SumoGui, PlatoonRunsToTheEndWithoutAClickAndMatchesSumo) {
  const auto gui = dir_.path() / "gui", plain = dir_.path() / "plain";
  ASSERT_EQ(run_platoon_cli(gui, {"--sumo-binary", "sumo-gui", "--gui-delay", "0"}), 0) << read_text(gui.string() + ".log");
  ASSERT_EQ(run_platoon_cli(plain, {"--sumo-binary", "sumo"}), 0) << read_text(plain.string() + ".log");
  const auto m = metrics_without_timing(gui);
  EXPECT_EQ(m, metrics_without_timing(plain));
  EXPECT_EQ(m["collisions"], 5);
  EXPECT_EQ(m["steps"], 400);
  EXPECT_EQ(read_text(gui / "trajectory.csv"), read_text(plain / "trajectory.csv"));
  EXPECT_NE(read_text(gui.string() + ".log").find("waiting for sumo-gui"), std::string::npos);
  EXPECT_EQ(processes_mentioning("sumo-gui", dir_.path().string()), 0);
}

// --keep-gui-open: racer-sumo says it waits for the window, writes nothing until sumo-gui has
// exited, then reads SUMO's complete outputs. SIGINT stands in for the user closing the window:
// sumo-gui quits cleanly on it, writing its outputs. Closing the window was tried outside the test
// with the WM_DELETE_WINDOW message a window manager sends (first to sumo-gui's "Simulation ended"
// note, then to its main window): the same complete outputs and results.
TEST_F(SumoGui, KeptOpenTheResultsComeOnceTheWindowIsClosed) {
  const auto kept = dir_.path() / "kept", plain = dir_.path() / "plain";
  ASSERT_EQ(run_platoon_cli(plain, {"--sumo-binary", "sumo"}), 0) << read_text(plain.string() + ".log");
  ::setenv("DISPLAY", display_->display().c_str(), 1);
  ChildProcess racer(platoon_argv(kept, {"--sumo-binary", "sumo-gui", "--gui-delay", "0", "--keep-gui-open"}),
                     kept.string() + ".log");
  ::unsetenv("DISPLAY");
  // Should an assertion end the test early, stopping racer-sumo would orphan its sumo-gui, which
  // waits for ever: stop that first.
  struct StopGuiFirst {
    ChildProcess& racer;
    ~StopGuiFirst() {
      if (const int gui = child_named(racer.pid(), "sumo-gui"); gui > 0) ::kill(gui, SIGKILL);
    }
  } stop_gui_first{racer};
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (read_text(kept.string() + ".log").find("close its window") == std::string::npos) {
    ASSERT_TRUE(racer.alive()) << read_text(kept.string() + ".log");
    ASSERT_LT(std::chrono::steady_clock::now(), deadline) << read_text(kept.string() + ".log");
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  std::this_thread::sleep_for(std::chrono::seconds(1));
  EXPECT_TRUE(racer.alive());  // still waiting for the window
  EXPECT_FALSE(fs::exists(kept / "metrics.json"));
  const int gui = child_named(racer.pid(), "sumo-gui");
  ASSERT_GT(gui, 0);
  ::kill(gui, SIGINT);
  ASSERT_EQ(racer.wait_for(std::chrono::seconds(60)), 0) << read_text(kept.string() + ".log");
  EXPECT_EQ(metrics_without_timing(kept), metrics_without_timing(plain));
  EXPECT_EQ(processes_mentioning("sumo-gui", dir_.path().string()), 0);
}

// sumo-gui shows a scenario it cannot load in its window and would wait there; with --quit-on-end
// it exits, and racer reports SUMO's message at once, leaving no window behind.
TEST_F(SumoGui, ABrokenScenarioGivesSumosMessageWithinSecondsAndNoWindowLeft) {
  SessionOptions so;
  so.backend = BackendKind::kLibtraci;
  so.sumo_binary = "sumo-gui";
  so.notice = [](const std::string&) {};
  ::setenv("DISPLAY", display_->display().c_str(), 1);
  test::expect_broken_scenario_reported(so, dir_.path(), 20.0);
  ::unsetenv("DISPLAY");
  EXPECT_EQ(test::child_processes(), 1);  // Xvfb only
}

TEST(SumoGuiOptions, SumoGuiNeedsLibtraciAndKeepingItOpenNeedsSumoGui) {
  ScratchDir dir;
  auto error_of = [&](BackendKind backend, const std::string& binary, bool keep_open) -> std::string {
    SessionOptions so;
    so.backend = backend;
    so.sumo_binary = binary;
    so.keep_gui_open = keep_open;
    so.net_file = dir.path() / "unused.net.xml";
    so.work_dir = dir.path() / "sumo";
    try {
      Session s(so);
    } catch (const InputError& e) {
      return e.what();
    }
    return "no error";
  };
  EXPECT_NE(error_of(BackendKind::kLibsumo, "/usr/bin/sumo-gui", false).find("needs the libtraci backend"),
            std::string::npos);
  EXPECT_NE(error_of(BackendKind::kLibtraci, "sumo", true).find("needs sumo-gui"), std::string::npos);
  EXPECT_TRUE(is_sumo_gui("sumo-gui"));
  EXPECT_TRUE(is_sumo_gui("/opt/sumo/bin/sumo-gui"));
  EXPECT_FALSE(is_sumo_gui("/opt/sumo-gui/bin/sumo"));
}

// A collision output cut off (as sumo-gui's was when racer read it before sumo-gui exited) is a
// clear error naming the file, never a count of zero.
TEST(SumoOutputs, ATruncatedCollisionOutputIsAnErrorNamingTheFile) {
  ScratchDir dir;
  const auto file = dir.path() / "collisions.xml";
  std::ofstream(file) << "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n\n<!-- generated on 2024 by Eclipse SUMO GUI";
  try {
    read_collision_output(file);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), file.string());
    EXPECT_EQ(e.line(), 3u) << "the line where it breaks off";
    EXPECT_NE(std::string(e.what()).find("collision output is not well-formed XML"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace racer::sumo
