#pragma once
// The sweep's report (study/sweep.h), written from the finished rows alone (study/sweep_store.h),
// so it can be redone at any time (--report-only): mean and 95 % CI over seeds, the analytic
// string stability of every model file, and a Markdown report with its tables.
#include <cstddef>
#include <string>
#include <vector>

#include "study/sweep_job.h"
#include "study/sweep_store.h"

namespace racer::sumo {

// Mean and 95 % CI half-width (Student t) over seeds, per scenario, model, penetration and metric.
struct Aggregate {
  std::string scenario, model;
  int penetration = 0;
  std::size_t runs = 0;
  std::vector<double> mean, ci95;  // run_metric_names() order; NaN where no run had a value
};
std::vector<Aggregate> aggregate(const SweepConfig& config, const std::vector<ResultRow>& rows);
std::string aggregates_csv(const std::vector<Aggregate>& aggregates);

// Student t quantile t_{0.975, dof} (dof >= 1).
double t975(std::size_t dof);

// Writes results: aggregate.csv, string_stability.csv and report.md into config.out_dir; with the
// rows of a fleet's makes (makes.csv), also makes_aggregate.csv and the report's section by make.
void write_sweep_report(const SweepConfig& config, const std::vector<ResultRow>& rows, const std::vector<MakeRow>& makes = {});

}  // namespace racer::sumo
