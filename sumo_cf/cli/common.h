#pragma once
// What every racer-sumo subcommand shares: the registry (one file per subcommand, as in
// racer-train), the model/backend/output options, and writing the trajectory CSV + metrics JSON.
#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "cli/subcommand.h"
#include "models/car_following_model.h"
#include "study/study.h"

namespace racer::sumo::cli {

// The registry and dispatch are racer-train's (cli/subcommand.h); this executable's registry holds
// only the racer-sumo commands linked into it.
using racer::cli::run_subcommands;
using racer::cli::Subcommand;
using racer::cli::SubcommandEntry;
using racer::cli::subcommands;

struct CommonOptions {
  std::string model_path;  // "" = SUMO alone (its --sumo-model drives everyone)
  std::string backend = "libsumo";
  std::string sumo_binary = "sumo";
  bool keep_gui_open = false;
  double gui_delay_ms = 1000.0;  // real time
  std::string netconvert = "netconvert";
  std::string out_dir;
  bool force = false;
  bool no_trajectory = false;
  int seed = 42;
  double step_length = 0.1;
  double vehicle_length = 5.0;
  double min_gap = 2.5;
  std::string sumo_model = "ACC";
  int threads = 1;
  // The driver layer (control/safety.h); each command sets its default before add_common_options:
  // off for platoon (model evaluation), sumo for ring and bottleneck (traffic studies).
  std::string safety = "sumo";
  SafetyOptions safety_options;
  // The ACC's set speed (--set-speed): road for traffic studies, model for platoon (a replay).
  std::string set_speed = "road";
};
void add_common_options(CLI::App& app, CommonOptions& o);
// --safety, --safety-headway, --safety-decel (also used by sweep).
void add_safety_options(CLI::App& app, std::string& mode, SafetyOptions& options);
// --set-speed road|model (ControllerOptions::set_speed_from_road); `mode` holds the command's default.
void add_set_speed_option(CLI::App& app, std::string& mode);

// Loaded model (nullptr without --model) and the StudyCommon built from the options; checks that
// the outputs may be written (--force) before anything runs.
struct Prepared {
  std::unique_ptr<CarFollowingModel> model;
  StudyCommon common;
};
Prepared prepare(const CommonOptions& o);

// "4m05s", "1h02m": elapsed times and ETAs on the progress lines.
std::string duration_text(double seconds);

// Prints fuel, CO2 and travel time by role (metrics["fuel"]), one line per role.
void print_fuel(const nlohmann::json& metrics);

// Prints who drove the model's vehicle-steps (metrics["drivers"]) and the own-command share, one
// line; nothing when no model drove.
void print_drivers(const nlohmann::json& metrics);

// Writes <out>/trajectory.csv (unless --no-trajectory) and <out>/metrics.json, prints a summary.
void write_outputs(const CommonOptions& o, const StudyResult& result);

}  // namespace racer::sumo::cli
