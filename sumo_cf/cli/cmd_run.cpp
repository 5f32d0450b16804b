// racer-sumo run: racer's models drive the ACC cars of any SUMO scenario (study/scenario_run.h).
#include <chrono>
#include <cstdio>
#include <iostream>
#include <unistd.h>

#include "cli/common.h"
#include "common/atomic_file.h"
#include "common/error.h"
#include "study/fleet_catalog.h"
#include "study/scenario_run.h"

namespace racer::sumo::cli {
namespace {

struct RunCliOptions {
  std::string sumocfg;
  std::vector<std::string> controls;  // TYPE=MODEL
  std::string fleet;                  // a catalog.json: one penetration target per make
  std::vector<std::string> fleet_weights;  // ID=W[,ID=W...]
  double share = -1.0;
  std::string from_type;
  long long seed = -1;
  double step_length = 0.0;
  double end = -1.0;
  double warmup = 0.0;
  double gridlock = 300.0;
  std::string teleport = "scenario";
  std::string backend = "libsumo";
  std::string sumo_binary = "sumo";
  std::string out_dir;
  bool force = false;
  bool trajectory = false;
  int threads = 1;
  std::string safety = "sumo";
  SafetyOptions safety_options;
  std::string set_speed = "road";
};

int run_cmd(const RunCliOptions& o) {
  const std::filesystem::path out(o.out_dir);
  const Overwrite ow = o.force ? Overwrite::kYes : Overwrite::kNo;
  check_can_write(out / "metrics.json", ow);
  check_can_write(out / "vehicles.csv", ow);
  if (o.trajectory) check_can_write(out / "trajectory.csv", ow);
  ScenarioRunOptions ro;
  ro.sumocfg = o.sumocfg;
  for (const auto& spec : o.controls) {
    const auto eq = spec.find('=');
    if (eq == std::string::npos || eq == 0 || eq + 1 == spec.size()) {
      throw InputError("--control '" + spec + "': expected TYPE=MODEL.json");
    }
    const std::string file = spec.substr(eq + 1);
    if (!std::filesystem::is_regular_file(file)) throw InputError(file, 0, "", "--control: no such model file");
    ro.fleet.push_back(load_fleet_entry(spec.substr(0, eq), file));
  }
  if (!o.fleet_weights.empty() && o.fleet.empty()) throw InputError("--fleet-weights needs --fleet CATALOG");
  if (!o.fleet.empty()) {
    if (o.share < 0.0 || o.from_type.empty()) {
      throw InputError("--fleet: a fleet of makes is a penetration run: add --share P --from-type T (each equipped vehicle of T becomes one make)");
    }
    const FleetCatalog catalog = read_fleet_catalog(o.fleet, split_weight_specs(o.fleet_weights));
    for (auto& e : fleet_entries(catalog)) ro.fleet.push_back(std::move(e));
  }
  ro.share = o.share;
  ro.from_type = o.from_type;
  ro.seed = o.seed >= 0 ? static_cast<std::uint64_t>(o.seed) : 0;
  ro.sumo_seed_set = o.seed >= 0;
  ro.session.seed = static_cast<int>(o.seed >= 0 ? o.seed % 2147483647 : 0);
  ro.session.backend = parse_backend(o.backend);
  ro.session.sumo_binary = o.sumo_binary;
  ro.safety = o.safety_options;
  ro.safety.mode = parse_safety(o.safety);
  ro.set_speed_from_road = o.set_speed == "road";
  ro.step_length_s = o.step_length;
  ro.end_s = o.end;
  ro.warmup_s = o.warmup;
  ro.gridlock_s = o.gridlock;
  ro.keep_configured_teleports = o.teleport == "scenario";
  ro.work_dir = std::filesystem::absolute(out) / "sumo";
  ro.record_trajectories = o.trajectory;
  ro.threads = o.threads;
  const bool tty = ::isatty(STDERR_FILENO) != 0;
  const auto t0 = std::chrono::steady_clock::now();
  ro.progress = [&](double t, double end) {
    if (!tty) return;
    const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (end > 0 && t > 0) {
      std::fprintf(stderr, "\r  t = %.0f / %.0f s, ETA %s   ", t, end, duration_text(wall / t * (end - t)).c_str());
    } else {
      std::fprintf(stderr, "\r  t = %.0f s   ", t);
    }
  };
  const ScenarioRunResult r = run_scenario(ro);
  if (tty) std::fprintf(stderr, "\n");
  write_file_atomically(out / "metrics.json", r.metrics.dump(2) + "\n", ow);
  write_file_atomically(out / "vehicles.csv", r.vehicles_csv, ow);
  if (o.trajectory) write_file_atomically(out / "trajectory.csv", traces_csv(r.traces), ow);
  const auto& m = r.metrics;
  auto num = [](const nlohmann::json& j, int digits = 3) -> std::string {
    if (!j.is_number()) return "n/a";
    char buf[40];
    std::snprintf(buf, sizeof(buf), "%.*f", digits, j.get<double>());
    return buf;
  };
  std::cout << "run " << m["sumocfg"].get<std::string>() << " (" << m["backend"].get<std::string>() << ", dt " << num(m["dt_s"], 2)
            << " s): " << m["steps"].get<std::size_t>() << " steps in " << num(m["wall_time_s"], 1) << " s ("
            << num(m["steps_per_s"], 0) << " steps/s)\n"
            << "  " << m["departed"].get<std::size_t>() << " vehicles departed, " << m["controlled_vehicles"].get<std::size_t>()
            << " driven by racer; collisions " << m["collisions"].get<std::size_t>() << " (" << m["collisions_involving_controlled"].get<std::size_t>()
            << " involving them), min gap " << num(m["min_gap_m"], 2) << " m, min TTC " << num(m["min_ttc_s"], 2) << " s, hard brakes "
            << m["hard_brakes"].get<std::size_t>() << "\n"
            << "  ended by " << m["ended_by"].get<std::string>() << " at t = " << num(nlohmann::json(m["begin_s"].get<double>() + m["duration_s"].get<double>()), 1)
            << " s; SUMO teleported " << m["teleports"].get<std::size_t>() << " vehicles (" << m["teleports_controlled"].get<std::size_t>()
            << " of racer's; --teleport " << o.teleport << ")\n";
  if (m["safety"] == "sumo") {
    std::cout << "  driver layer (--safety sumo): " << num(m["safety_interventions"], 2) << " interventions per 1000 vehicle-steps, "
              << m["handovers"].get<std::size_t>() << " hand-overs, " << num(nlohmann::json(100.0 * m["handover_share"].get<double>()), 1)
              << " % of the steps driven by SUMO's model\n";
  }
  print_drivers(m);
  if (m["envelope_clamped_fraction"].get<double>() > 0) {
    std::cout << "  current state outside the training envelope (clamped) in " << num(nlohmann::json(100.0 * m["envelope_clamped_fraction"].get<double>()), 2)
              << " % of model calls\n";
  }
  print_fuel(m);
  for (const auto& e : m["fleet"]) {
    if (!e.contains("make")) continue;
    std::cout << "  make " << e["make"].get<std::string>() << " (weight " << num(e["weight"], 2) << ", " << e["model"].get<std::string>()
              << "): " << e["departed"].get<std::size_t>() << " vehicles, collisions " << e["collisions"].get<std::size_t>()
              << ", interventions " << num(e.value("safety_interventions", nlohmann::json()), 2) << " per 1000 vehicle-steps, "
              << e.value("handovers", std::size_t{0}) << " hand-overs, fuel " << num(e["fuel"]["fuel_l_per_100km"], 2)
              << " l/100 km, CO2 " << num(e["fuel"]["co2_g_per_km"], 1) << " g/km\n";
  }
  std::cout << "  wrote " << (out / "metrics.json").string() << ", " << (out / "vehicles.csv").string()
            << (o.trajectory ? ", " + (out / "trajectory.csv").string() : "") << "; SUMO's outputs in " << (out / "sumo" / "outputs").string()
            << "\n";
  return 0;
}

const Subcommand kRun{"run", "Drive the ACC cars of any SUMO scenario (.sumocfg) with racer's models", [](CLI::App& app) {
  auto o = std::make_shared<RunCliOptions>();
  app.add_option("--sumocfg", o->sumocfg, "The SUMO configuration to run (never modified; racer runs a derived copy in OUT/sumo)")
      ->required();
  app.add_option("--control", o->controls,
                 "TYPE=MODEL.json: every vehicle of vType (or vTypeDistribution) TYPE is driven by MODEL from departure to "
                 "arrival; repeat for a fleet. With --share/--from-type, a TYPE the scenario does not define is a new type, "
                 "a copy of --from-type")
      ->take_all();
  app.add_option("--fleet", o->fleet,
                 "CATALOG.json (racer-train catalog): a fleet of car makes, one new type (a copy of --from-type) and model "
                 "per group with a recommended model; each equipped vehicle becomes one make, drawn from its id and --seed "
                 "independently of the equipped draw (so it keeps its make at every --share). Needs --share/--from-type; "
                 "no --control may then name a new type");
  app.add_option("--fleet-weights", o->fleet_weights,
                 "ID=W[,ID=W...]: the makes' weights in the draw (default 1 for every group with a recommended model; "
                 "0 leaves a make out)")
      ->take_all();
  app.add_option("--share", o->share, "Penetration: the fraction in [0, 1] of --from-type's departing vehicles switched to the new type (or to the makes of --fleet)");
  app.add_option("--from-type", o->from_type, "Penetration: the vType whose vehicles are switched (and copied as the new type)");
  app.add_option("--seed", o->seed, "Which vehicles are switched (a draw per vehicle id), and SUMO's seed; default: the "
                                    "configuration's seed, draw seed 0");
  app.add_option("--step-length", o->step_length,
                 "Force the simulation step, s (default: the models' data step, whatever the scenario's)");
  app.add_option("--end", o->end, "Stop at this simulation time, s (default: the configuration's end)");
  app.add_option("--warmup", o->warmup, "The traffic statistics (throughput, mean speed, stops) count from here, s")
      ->capture_default_str();
  app.add_option("--gridlock", o->gridlock,
                 "End the run once no vehicle has moved, departed or arrived for this long, s (0: never; a scenario "
                 "without an end would otherwise run forever in a gridlock)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  app.add_option("--teleport", o->teleport,
                 "scenario: SUMO teleports a vehicle stuck in a jam as the configuration says (--time-to-teleport, "
                 "SUMO's 300 s by default), so the scenario is the one its author knows; off: never (a jam stays a jam)")
      ->check(CLI::IsMember({"scenario", "off"}))
      ->capture_default_str();
  app.add_option("--backend", o->backend, "libsumo (in-process, fast) or libtraci (a separate sumo/sumo-gui)")
      ->check(CLI::IsMember({"libsumo", "libtraci"}))
      ->capture_default_str();
  app.add_option("--sumo-binary", o->sumo_binary, "With --backend libtraci: the program to start, e.g. sumo-gui")->capture_default_str();
  app.add_option("--out", o->out_dir, "Output folder: metrics.json, vehicles.csv, sumo/ (derived scenario, SUMO's outputs, logs)")
      ->required();
  app.add_flag("--force", o->force, "Replace outputs that already exist in --out");
  add_safety_options(app, o->safety, o->safety_options);
  add_set_speed_option(app, o->set_speed);
  app.add_option("--threads", o->threads,
                 "Threads each learned model may split a step's vehicles over (pays from about a hundred\n"
                 "vehicles of one model; 2 on a 2-core machine). Results do not depend on it")
      ->check(CLI::Range(1, 64))
      ->capture_default_str();
  app.add_flag("--trajectory", o->trajectory, "Also write trajectory.csv of the vehicles racer drives (large for big scenarios)");
  return std::function<int()>([o] { return run_cmd(*o); });
}, 25};

}  // namespace
}  // namespace racer::sumo::cli
