#pragma once
// What a sweep runs and what identifies each run (study/sweep.h): the configuration, the jobs it
// lists, a job's key (scenario:model:penetration:seed, the --job argument and the results' row key)
// and the fingerprint of everything that changes a job's result, so a resumed sweep reuses a
// finished row only when it would come out the same.
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include "study/study.h"

namespace racer::sumo {

inline constexpr const char* kHumanModel = "human";      // the 0 % runs: no equipped vehicle
inline constexpr const char* kSumoAccModel = "sumo-acc";  // SUMO's built-in ACC as the equipped type

struct SweepModel {
  SweepModel() = default;
  SweepModel(std::string name_, std::string path_) : name(std::move(name_)), path(std::move(path_)) {}  // a model file, or sumo-acc
  std::string name;  // [A-Za-z0-9_.-]+, the CSV's model column
  std::string path;  // model file; empty for sumo-acc and for a fleet
  // A fleet of car makes (--fleet, study/fleet_catalog.h): its catalog and --fleet-weights; each
  // equipped vehicle of a run becomes one make, as in `racer-sumo run --fleet`. A user's scenario only.
  std::filesystem::path catalog;
  std::vector<std::string> weights;
  bool is_fleet() const { return !catalog.empty(); }
  // racer's models drive its equipped vehicles (a model file or a fleet), so the driver layer's
  // accounting applies; false for SUMO's ACC.
  bool racer_drives() const { return !path.empty() || is_fleet(); }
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

// The config's model of that name (nullptr: none).
const SweepModel* find_model(const SweepConfig& config, const std::string& name);

// A model's or a scenario's name in a key: [A-Za-z0-9_.-]+ (the CSV's columns hold it as it is).
bool is_valid_sweep_name(const std::string& name);
// A key's (and a results row's) penetration or seed: a whole number in [0, 1e9].
bool parse_job_number(const std::string& text, int& out);
// A number as the sweep writes it, into the fingerprint and its CSVs: %.17g, which reads back as
// the same double (a changed setting is a changed fingerprint, however small); "nan" for NaN.
std::string exact_number(double x);

}  // namespace racer::sumo
