#pragma once
// The sweep's results on disk (study/sweep.h): one CSV row per finished job, appended by the job's
// own process, keyed by the job and its fingerprint (study/sweep_job.h). A sweep killed at any
// moment resumes from this file: a row is written whole or cut off again, and only rows of the
// current configuration are read back.
#include <filesystem>
#include <string>
#include <vector>

#include "study/sweep_job.h"

namespace racer::sumo {

// The CSV: config,scenario,model,penetration,seed,<run_metric_names()>.
std::string results_header();
struct ResultRow {
  SweepJob job;
  std::vector<double> values;  // run_metric_names() order
};
// Complete rows whose config column matches config_fingerprint(config, row's scenario, row's model) (a truncated
// last line, from a run killed mid-write, is skipped; rows of other configurations stay in the
// file but are not returned). A missing file has no rows.
std::vector<ResultRow> read_results(const std::filesystem::path& csv, const SweepConfig& config);
// Cuts a partial last line (no newline) off the file, so the next append starts a fresh line.
void repair_results(const std::filesystem::path& csv);
// One row, written with a single write() under an exclusive lock (safe with concurrent workers),
// the header first if the file is empty, then flushed to disk.
void append_result(const std::filesystem::path& csv, const std::string& fingerprint, const ResultRow& row);
std::string format_row(const std::string& fingerprint, const ResultRow& row);

}  // namespace racer::sumo
