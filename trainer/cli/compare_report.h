#pragma once
// What `racer-train compare` reports, apart from how the runs are made (cmd_compare.cpp): one row
// per run, the markdown tables (every run, certification, mean ± sd over seeds) and the JSON of
// compare.json. Kept apart so the command reads as "train, judge, write" and the table's columns
// are defined in one place for both the markdown and the JSON summary.
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "calibrate/calibrate.h"
#include "certify/certify.h"
#include "data/dataset.h"
#include "eval/closed_loop.h"
#include "models/net_spec.h"
#include "train/rdc_analysis.h"
#include "train/trainer.h"

namespace racer::cli {

// One row of the table: a calibrated OVRV (id ovrv_<objective>) or a trained net (id <model>_seed<k>).
struct CompareRun {
  std::string id, model;
  bool learned = false;
  std::uint64_t seed = 0;
  Objective objective = Objective::kAccel;
  std::filesystem::path model_file, rdc_file;
  std::vector<std::filesystem::path> trace_files;  // one per test span
  bool reused = false;
  SpansMetrics test;  // per test file and pooled
  RdcReport rdc;
  nlohmann::json training;            // nets: epochs, best epoch, times; OVRV: parameters and Ceres figures
  std::optional<CertifyReport> cert;  // when certification ran
};

// The settings the markdown's header states.
struct CompareHeader {
  const Runs& runs;  // the data, its targets and split
  NetSpec arch;
  TrainConfig train;
  double certify_budget_s;  // 0: certification was skipped (no certification table)
  int warmup_rows;          // every model's closed loop starts after these rows of true history
};

// "YES t=12.3s" or "no".
std::string crash_text(const CompareRun& r);

// compare.md: every run, the certification table, mean ± sd per model, and with several test files
// the closed-loop spacing RMSE per test file.
std::string compare_markdown(const std::vector<CompareRun>& runs, const CompareHeader& h);

// One entry of compare.json's "runs" (file paths relative to the output folder dir).
nlohmann::json compare_run_json(const CompareRun& r, const std::filesystem::path& dir);

// compare.json's "summary": per model, mean and sd of every table column (pooled over the test
// files), crashes, certified runs, and per test file the closed-loop spacing RMSE and crashes.
nlohmann::json compare_summary_json(const std::vector<CompareRun>& runs, const Runs& data);

// compare.json's "split" for several files or held-out runs: the protocol and every span.
nlohmann::json compare_split_json(const Runs& data);

}  // namespace racer::cli
