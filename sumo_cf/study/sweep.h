#pragma once
// The ACC-penetration sweep: scenario x model x penetration x seed, one child process per run
// (libsumo is a process-wide singleton, so parallel runs cannot share a process), results appended
// row by row to a CSV keyed by the run configuration, so an interrupted sweep resumes where it
// stopped; then mean and 95 % CI over seeds, the analytic string stability of every model file,
// and a Markdown report.
//
// In three parts, each with its own job: sweep_job.h (the configuration, the jobs and what
// identifies one: its key and the fingerprint a resumed sweep compares), sweep_store.h (the
// results file: reading, appending, repairing a cut-off row) and sweep_report.h (the aggregates
// and the report). This header brings all three, and runs one job.
#include <vector>

#include <nlohmann/json.hpp>

#include "study/sweep_job.h"
#include "study/sweep_report.h"
#include "study/sweep_store.h"

namespace racer::sumo {

// One run, in this process: builds the study for the job, returns its metrics (and writes its
// trajectory CSV where config.trajectories asks for it). `fleet`, when given, receives the run's
// per-model breakdown (metrics["fleet"] of a user's scenario; null elsewhere): the makes of a fleet.
std::vector<double> run_sweep_job(const SweepConfig& config, const SweepJob& job, nlohmann::json* fleet = nullptr);

}  // namespace racer::sumo
