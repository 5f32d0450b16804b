#pragma once
// Things every racer-train subcommand shares: loading a trajectory by path (format detected from
// the header), the output conventions (JSON for machines, a table for people, --force to replace
// an existing output) and the common data options.
#include <filesystem>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "common/atomic_file.h"
#include "data/dataset.h"
#include "data/trajectory.h"
#include "train/rollout_loss.h"

namespace racer::cli {

// Options shared by every command that reads trajectories: the files (one or several runs of a
// car; paths or globs), the held-out test files of the leave-runs-out protocol, and the
// acceleration-target interval (0.1 s, or the paper's smoother 0.5 s).
struct DataOptions {
  std::vector<std::string> paths;
  std::vector<std::string> test_paths;  // --test-files: empty = split 80/10/10 inside every file
  std::vector<std::string> val_paths;   // --val-files (train, compare): whole validation runs
  double accel_interval_s = 0.1;
  std::string pair;  // for multi-vehicle files: which link, e.g. "1" for vehicle 1 -> 2
};
void add_data_options(CLI::App& app, DataOptions& opts);
// --val-files, for the commands that select a model on validation rows (train, compare).
void add_validation_option(CLI::App& app, DataOptions& opts);

// The files of `patterns` in order: a pattern with * ? or [ is a glob (sorted matches; one that
// matches nothing is an InputError naming it), anything else a path that must exist. A file given
// twice (also through two patterns) counts once.
std::vector<std::string> expand_data_paths(const std::vector<std::string>& patterns, const std::string& option);

// The rollout-training options (train/rollout_loss.h), shared by train and compare.
void add_rollout_options(CLI::App& app, RolloutConfig& rollout);
// The streaming network's options (racer-s, train/rollout_loss.h StreamConfig), shared likewise.
void add_stream_options(CLI::App& app, StreamConfig& stream);

// Reads the data files, --test-files and --val-files (neither need be listed among the data files too),
// with the link of --link, and makes their targets and split (data/dataset.h make_runs). Every file
// must have the first file's format and time step. InputError (exit 2) naming the file or the
// option otherwise, if a validation file is also a test file, or if --link is not a non-negative
// integer. need_train: a split must leave a file to train on (train, calibrate, compare), not so for
// evaluate.
Runs load_runs(const DataOptions& opts, bool need_train = true);

struct OutputOptions {
  std::string json_path;  // "" = none; "-" = stdout
  bool force = false;
  Overwrite overwrite() const { return force ? Overwrite::kYes : Overwrite::kNo; }
};
void add_output_options(CLI::App& app, OutputOptions& opts);

// Writes JSON to opts.json_path (atomically; "-" prints to stdout).
// main() calls reserve_stdout_for_json() when the command line asks for "--json -": from then on
// everything else printed to stdout goes to stderr, and emit_json writes to the real stdout.
void reserve_stdout_for_json();
void emit_json(const OutputOptions& opts, const nlohmann::json& doc);

// Ctrl-C during training (train, compare): the first one asks the run to finish its batch and save a
// checkpoint; a second one kills at once (the handler restores the default action).
void arm_interrupt();       // installs the handler and clears the request
void disarm_interrupt();    // restores the default action
bool interrupt_requested();

// Formats a number for tables: fixed with `digits` decimals, "nan" for NaN.
std::string fmt(double x, int digits = 3);

}  // namespace racer::cli
