#include "cli/cli_common.h"

#include <glob.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <set>
#include <iostream>
#include <sstream>
#include <stdexcept>

#include "common/error.h"
#include "data/readers.h"

namespace racer::cli {

void add_rollout_options(CLI::App& app, RolloutConfig& rollout) {
  app.add_option("--rollout-steps", rollout.steps,
                 "Rollout training: also minimise the spacing error of K-step closed-loop rollouts\n"
                 "from random train rows, back-propagated through the simulation (0 = off; 80 is the\n"
                 "measured recipe for a window model meant to drive, see docs/results.md). K grows\n"
                 "from --rollout-start, doubling every --rollout-grow-every epochs, up to this.\n"
                 "-1 (the default): the model's own, 200 from K = 20 for racer-s, off for the others")
      ->capture_default_str();
  app.add_option("--rollout-start", rollout.steps_start, "Rollout training: K in the first epoch")
      ->capture_default_str();
  app.add_option("--rollout-grow-every", rollout.grow_every,
                 "Rollout training: epochs between doublings of K")
      ->capture_default_str();
  app.add_option("--rollout-batch", rollout.starts, "Rollout training: rollouts per optimiser step")
      ->capture_default_str();
  app.add_option("--rollout-weight", rollout.weight,
                 "Rollout training: weight of the rollout spacing MSE (m^2) in the loss")
      ->capture_default_str();
  app.add_option("--rollout-max-evals", rollout.max_window_evals,
                 "Rollout training: memory cap, at most this many model calls (batch x K) per step")
      ->capture_default_str();
}

void add_stream_options(CLI::App& app, StreamConfig& stream) {
  app.add_option("--stream-steps", stream.steps,
                 "racer-s: rows per teacher-forced training stream (its LSTM state carried through\n"
                 "them, back-propagated through time after a warm-up of --seq rows); 0 trains it on\n"
                 "windows like racer-m")
      ->capture_default_str();
  app.add_option("--stream-batch", stream.starts, "racer-s: streams per optimiser step")->capture_default_str();
}

void add_data_options(CLI::App& app, DataOptions& opts) {
  app.add_option("data", opts.paths,
                 "Trajectory CSVs, one or several runs of one car (paths or quoted globs like\n"
                 "'runs/dyn_*_BMW_I3.csv'): time_s,lead_speed_mps,follower_speed_mps,spacing_m (10 Hz),\n"
                 "3-vehicle platoon files or OpenACC files (see docs/guide.md, 'Data formats'), all of one\n"
                 "format and time step. Every file is split 80/10/10 in time order, unless --test-files")
      ->required();
  app.add_option("--test-files", opts.test_paths,
                 "Leave runs out: these files (paths or globs; they may also match the data files) are\n"
                 "held out whole for the test, and never reach training, validation or the\n"
                 "normalisation; every other file trains on its first 90 % and validates on the rest");
  app.add_option("--accel-interval", opts.accel_interval_s,
                 "Target acceleration a=(v(t+d)-v(t))/d over d seconds: 0.1 (default) or the paper's\n"
                 "smoother 0.5; must be a whole number of time steps")
      ->check(CLI::PositiveNumber);
  app.add_option("--link", opts.pair,
                 "For multi-vehicle files, which link to use: 0 = leader -> first follower (default)");
}

void add_validation_option(CLI::App& app, DataOptions& opts) {
  app.add_option("--val-files", opts.val_paths,
                 "With --test-files: these files (paths or globs) validate whole, every row of each its own\n"
                 "closed loop for the model selection, and never reach training or the normalisation; the\n"
                 "other non-test files then train on all their rows (instead of 90 %, validating on the\n"
                 "rest), so the model is selected on runs it never trained on");
}

void add_output_options(CLI::App& app, OutputOptions& opts) {
  app.add_option("--json", opts.json_path, "Also write the results as JSON to this file ('-' = stdout)");
  app.add_flag("--force", opts.force, "Replace output files that already exist");
}

namespace {
// With --json -, stdout carries the JSON document only (so `racer-train ... --json - | jq` works);
// the tables meant for people are moved to stderr. -1 until reserve_stdout_for_json() runs.
int json_fd = -1;
}  // namespace

void reserve_stdout_for_json() {
  if (json_fd >= 0) return;
  std::fflush(stdout);
  std::cout.flush();
  json_fd = ::dup(STDOUT_FILENO);
  if (json_fd >= 0) ::dup2(STDERR_FILENO, STDOUT_FILENO);
}

namespace {
volatile std::sig_atomic_t interrupt_flag = 0;
}  // namespace

extern "C" void racer_cli_on_sigint(int) {
  interrupt_flag = 1;
  // Only async-signal-safe calls here.
  static const char msg[] = "\nracer-train: interrupted: finishing the current batch and saving a checkpoint "
                            "(Ctrl-C again to abort without one)\n";
  const ssize_t unused = ::write(STDERR_FILENO, msg, sizeof msg - 1);
  (void)unused;
  std::signal(SIGINT, SIG_DFL);
}

void arm_interrupt() {
  interrupt_flag = 0;
  std::signal(SIGINT, racer_cli_on_sigint);
}
void disarm_interrupt() { std::signal(SIGINT, SIG_DFL); }
bool interrupt_requested() { return interrupt_flag != 0; }

std::vector<std::string> expand_data_paths(const std::vector<std::string>& patterns, const std::string& option) {
  std::vector<std::string> out;
  std::set<std::string> seen;  // canonical paths
  auto add = [&](const std::string& path) {
    std::error_code ec;
    const std::string key = std::filesystem::weakly_canonical(path, ec).string();
    if (seen.insert(ec ? path : key).second) out.push_back(path);
  };
  for (const std::string& p : patterns) {
    if (p.find_first_of("*?[") == std::string::npos) {
      std::error_code ec;
      if (!std::filesystem::is_regular_file(p, ec)) {
        throw InputError(p, 0, option, std::filesystem::exists(p, ec) ? "is not a file" : "no such file");
      }
      add(p);
      continue;
    }
    glob_t g{};
    const int rc = ::glob(p.c_str(), 0, nullptr, &g);
    std::vector<std::string> matches;
    if (rc == 0) {
      for (std::size_t i = 0; i < g.gl_pathc; ++i) {
        std::error_code ec;
        if (std::filesystem::is_regular_file(g.gl_pathv[i], ec)) matches.emplace_back(g.gl_pathv[i]);
      }
    }
    globfree(&g);
    if (matches.empty()) throw InputError(p, 0, option, "this pattern matches no file");
    for (const std::string& m : matches) add(m);
  }
  return out;
}

Runs load_runs(const DataOptions& opts, bool need_train) {
  int link = 0;
  if (!opts.pair.empty()) {
    bool ok = false;
    try {
      std::size_t used = 0;
      link = std::stoi(opts.pair, &used);
      ok = used == opts.pair.size() && link >= 0;
    } catch (const std::exception&) {
    }
    if (!ok) throw InputError("", 0, "--link", "'" + opts.pair + "' is not a link number (0, 1, ...)");
  }
  std::vector<std::string> paths = expand_data_paths(opts.paths, "data");
  const std::vector<std::string> tests = expand_data_paths(opts.test_paths, "--test-files");
  const std::vector<std::string> vals = expand_data_paths(opts.val_paths, "--val-files");
  auto key = [](const std::string& p) {
    std::error_code ec;
    const std::string k = std::filesystem::weakly_canonical(p, ec).string();
    return ec ? p : k;
  };
  std::set<std::string> test_keys, val_keys;
  for (const std::string& t : tests) test_keys.insert(key(t));
  for (const std::string& v : vals) val_keys.insert(key(v));  // (one also a test file: split_runs refuses it)
  {
    std::set<std::string> listed;
    for (const std::string& p : paths) listed.insert(key(p));
    for (const auto* extra : {&tests, &vals})
      for (const std::string& t : *extra)
        if (listed.insert(key(t)).second) paths.push_back(t);
  }
  // One model reads one kind of file: a pair file and a platoon file mean different things by
  // --link, so mixing formats is refused rather than guessed at.
  const CsvFormat format = detect_format(paths.front());
  std::vector<Trajectory> files;
  std::vector<bool> test_flags, val_flags;
  for (const std::string& p : paths) {
    const CsvFormat f = detect_format(p);
    if (f != format) {
      throw InputError(p, 0, "",
                       "is a " + to_string(f) + " file but " + paths.front() + " is a " + to_string(format) +
                           " file: the runs of one model must all have one format");
    }
    files.push_back(read_trajectory(p, {}, link));
    test_flags.push_back(test_keys.count(key(p)) > 0);
    val_flags.push_back(val_keys.count(key(p)) > 0);
  }
  if (vals.empty()) val_flags.clear();
  if (tests.empty()) test_flags.clear();
  return make_runs(std::move(files), opts.accel_interval_s, test_flags, need_train, val_flags);
}

void emit_json(const OutputOptions& opts, const nlohmann::json& doc) {
  if (opts.json_path.empty()) return;
  if (opts.json_path == "-") {
    const std::string text = doc.dump(1) + "\n";
    std::fflush(stdout);
    std::cout.flush();
    const int fd = json_fd >= 0 ? json_fd : STDOUT_FILENO;
    std::size_t done = 0;
    while (done < text.size()) {
      const ssize_t n = ::write(fd, text.data() + done, text.size() - done);
      if (n <= 0) throw std::runtime_error("could not write the JSON to standard output");
      done += static_cast<std::size_t>(n);
    }
    return;
  }
  write_file_atomically(opts.json_path, doc.dump(1) + "\n", opts.overwrite());
}

std::string fmt(double x, int digits) {
  if (std::isnan(x)) return "nan";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", digits, x);
  return buf;
}

}  // namespace racer::cli
