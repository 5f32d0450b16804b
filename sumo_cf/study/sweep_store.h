#pragma once
// The sweep's results on disk (study/sweep.h): one CSV row per finished job, appended by the job's
// own process, keyed by the job and its fingerprint (study/sweep_job.h). A sweep killed at any
// moment resumes from this file: a row is written whole or cut off again, and only rows of the
// current configuration are read back.
#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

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

// A fleet's runs by make (makes.csv beside runs.csv): config,scenario,model,penetration,seed,make,
// <make_metric_names()>, one row per make and run, appended by the job's process before its row of
// runs.csv (a run killed in between is redone, and the first rows of a job and make count).
const std::vector<std::string>& make_metric_names();  // vehicles, collisions, safety_interventions, ...
std::string make_results_header();
struct MakeRow {
  SweepJob job;
  std::string make;
  std::vector<double> values;  // make_metric_names() order
};
// The rows of a run's metrics["fleet"] entries that are makes (none for a single model).
std::vector<MakeRow> make_rows(const SweepJob& job, const nlohmann::json& fleet);
void append_make_results(const std::filesystem::path& csv, const std::string& fingerprint, const std::vector<MakeRow>& rows);
// As read_results: complete rows of the current configuration, once per job and make.
std::vector<MakeRow> read_make_results(const std::filesystem::path& csv, const SweepConfig& config);

}  // namespace racer::sumo
