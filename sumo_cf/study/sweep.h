#pragma once
// The ACC-penetration sweep: scenario x model x penetration x seed, one child process per run
// (libsumo is a process-wide singleton, so parallel runs cannot share a process), results appended
// row by row to a CSV keyed by the run configuration, so an interrupted sweep resumes where it
// stopped; then mean and 95 % CI over seeds, the analytic string stability of every model file,
// and a Markdown report.
#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "study/study.h"

namespace racer::sumo {

inline constexpr const char* kHumanModel = "human";      // the 0 % runs: no equipped vehicle
inline constexpr const char* kSumoAccModel = "sumo-acc";  // SUMO's built-in ACC as the equipped type

struct SweepModel {
  std::string name;  // [A-Za-z0-9_.-]+, the CSV's model column
  std::string path;  // model file; empty for sumo-acc
};

struct SweepConfig {
  // ring | bottleneck | platoon | onramp, or the user's scenario (sumocfg, named by user_scenario_name())
  std::vector<std::string> scenarios{"ring", "bottleneck", "onramp"};
  std::vector<int> penetrations{0, 20, 40, 60, 80, 100};     // percent
  std::vector<SweepModel> models;                            // sumo-acc included as a model without a path
  std::vector<int> seeds{0, 1, 2, 3, 4};
  std::string human_model = "Krauss";
  double sigma = 0.5;
  std::string backend = "libsumo";
  std::string netconvert = "netconvert";
  double step_length = 0.1;
  // The driver layer behind the models (control/safety.h): on by default, so no study number
  // comes from cars driving into each other; interventions and hand-overs are reported per run.
  SafetyOptions safety = [] { SafetyOptions s; s.mode = SafetyMode::kSumo; return s; }();
  bool set_speed_from_road = true;  // ControllerOptions::set_speed_from_road, on every road
  // Run lengths: short enough that the default sweep fits in 30 minutes on 2 cores.
  int ring_vehicles = 22;
  double ring_length_m = RingSpec{}.circumference_m, ring_duration_s = 300.0, ring_perturb_at_s = 20.0;
  // A small braking pulse (1 m/s below the initial speed): large enough to measure, small enough
  // to stay in the linear regime the analytic condition describes (a full stop saturates the
  // speed spreads at 0 and hides the growth).
  double ring_perturb_decel = 1.0, ring_perturb_s = 1.0;
  double bottleneck_length_m = 1500.0, bottleneck_neck_start_m = 700.0, bottleneck_neck_end_m = 1000.0;
  double bottleneck_demand = 1800.0, bottleneck_duration_s = 600.0, bottleneck_warmup_s = 120.0;
  // The bottleneck's braking pulse at the end of the warm-up (study.h BottleneckOptions).
  double bottleneck_perturb_decel = 1.0, bottleneck_perturb_s = 1.0;
  int platoon_followers = 10;
  double platoon_duration_s = 90.0;
  int onramp_lanes = 2;
  double onramp_demand = 3000.0, onramp_ramp_demand = 600.0, onramp_duration_s = 480.0, onramp_warmup_s = 120.0;
  // A user's scenario: its configuration, the vType whose vehicles are equipped (a share of its
  // departing vehicles is switched to a copy, driven by the model; or to SUMO's ACC), when to stop
  // (<= 0: the configuration's end) and from when the traffic statistics count.
  std::filesystem::path sumocfg;
  std::string from_type;
  double scenario_end_s = 0.0, scenario_warmup_s = 0.0;
  std::string user_scenario_name() const;  // the configuration's file stem, as a valid name
  std::filesystem::path out_dir;
  bool trajectories = true;  // keep trajectory CSVs of the first seed at the lowest and highest penetration
};

struct SweepJob {
  std::string scenario, model;
  int penetration = 0;
  int seed = 0;
  std::string key() const;  // "scenario:model:penetration:seed" (the --job argument)
};
// InputError on a malformed key; `config` adds its user scenario's name to the built-in ones.
SweepJob parse_job(const std::string& key, const SweepConfig* config = nullptr);
bool is_builtin_scenario(const std::string& name);  // ring, bottleneck, platoon, onramp

// Every run of the sweep, in a fixed order. The 0 % runs have no equipped vehicle and so do not
// depend on the model: they run once, as model "human", and count for every model.
std::vector<SweepJob> sweep_jobs(const SweepConfig& config);

// A hash of everything that changes a run's result (the shared and that scenario's run parameters,
// and that model's file contents): the CSV's config column, so a changed setting or a retrained
// model does not reuse old rows, while adding seeds, penetrations, scenarios or models keeps every
// finished run.
std::string config_fingerprint(const SweepConfig& config, const std::string& scenario, const std::string& model);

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

// One run, in this process: builds the study for the job, returns its metrics (and writes its
// trajectory CSV where config.trajectories asks for it).
std::vector<double> run_sweep_job(const SweepConfig& config, const SweepJob& job);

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

// Writes results: aggregate.csv, string_stability.csv and report.md into config.out_dir.
void write_sweep_report(const SweepConfig& config, const std::vector<ResultRow>& rows);

}  // namespace racer::sumo
