// racer-sumo sweep: the ACC-penetration study (study/sweep.h). The parent lists the runs, skips
// those already in <out>/runs.csv, and starts racer-sumo itself once per run (--job KEY) on
// --jobs workers; each child appends its own row. --dry-run prints those child commands instead,
// for GNU parallel or a Slurm array (scripts/sweep.sbatch); --report-only then aggregates.
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <deque>
#include <fstream>
#include <iostream>
#include <map>
#include <set>
#include <thread>

#include "cli/common.h"
#include "common/error.h"
#include "common/text.h"
#include "runtime/model_file.h"
#include "sim/process.h"
#include "sim/user_scenario.h"
#include "study/fleet_catalog.h"
#include "study/sweep.h"

namespace racer::sumo::cli {
namespace {

struct SweepCliOptions {
  SweepConfig config;
  std::vector<std::string> models;  // NAME=FILE or FILE
  std::string fleet;                // [NAME=]CATALOG.json: a fleet of makes as one model
  std::vector<std::string> fleet_weights;
  bool no_sumo_acc = false;
  std::string scenarios = "ring,bottleneck,onramp";
  bool scenarios_given = false;
  std::string penetrations = "0,20,40,60,80,100";
  int seeds = 5;
  int first_seed = 0;
  int jobs = 0;
  bool dry_run = false, report_only = false, no_trajectories = false;
  std::string job;
  std::string plot_script;
  std::string safety = "sumo";
  std::string set_speed = "road";
};

// The argv this process got (from /proc, so the children repeat it exactly).
std::vector<std::string> own_argv() {
  std::ifstream in("/proc/self/cmdline", std::ios::binary);
  std::vector<std::string> out;
  std::string arg;
  while (std::getline(in, arg, '\0')) out.push_back(arg);
  return out;
}

std::string shell_quote(const std::string& s) {
  if (!s.empty() && s.find_first_not_of("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-.,:/=+") ==
                        std::string::npos) {
    return s;
  }
  std::string out = "'";
  for (char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

// The child's command line: our own, without the options that only concern the parent.
std::vector<std::string> child_argv(const std::string& job) {
  auto argv = own_argv();
  // Resolved once, at the first job: a racer-sumo rebuilt during a long sweep leaves /proc/self/exe
  // pointing at a deleted file, which canonical() cannot resolve.
  static const std::string self = std::filesystem::canonical("/proc/self/exe").string();
  std::vector<std::string> out{self};
  for (std::size_t i = 1; i < argv.size(); ++i) {
    const std::string& a = argv[i];
    if (a == "--dry-run" || a == "--report-only") continue;
    if (a == "--jobs" || a == "--plot-script") { ++i; continue; }
    if (a.rfind("--jobs=", 0) == 0 || a.rfind("--plot-script=", 0) == 0) continue;
    // --out relative to our directory: the child runs in the same one, so it stays valid.
    out.push_back(a);
  }
  out.push_back("--job");
  out.push_back(job);
  return out;
}

SweepConfig build_config(const SweepCliOptions& o) {
  SweepConfig c = o.config;
  c.scenarios = split_list(o.scenarios);
  for (const auto& s : c.scenarios) {
    if (!is_builtin_scenario(s)) throw InputError("--scenarios: unknown scenario '" + s + "' (ring, bottleneck, platoon, onramp)");
  }
  if (!c.sumocfg.empty()) {
    // The user's scenario, and the built-in roads only where --scenarios names them.
    if (c.from_type.empty()) throw InputError("--sumocfg needs --from-type T: the vType whose vehicles are equipped");
    c.sumocfg = std::filesystem::absolute(c.sumocfg);
    if (!o.scenarios_given) c.scenarios.clear();
    c.scenarios.push_back(c.user_scenario_name());
  } else if (!c.from_type.empty()) {
    throw InputError("--from-type is for a user's scenario (--sumocfg FILE)");
  }
  if (c.scenarios.empty()) throw InputError("--scenarios: name at least one of ring, bottleneck, platoon, onramp");
  c.penetrations.clear();
  for (const auto& p : split_list(o.penetrations)) {
    int v = -1;
    try {
      std::size_t used = 0;
      v = std::stoi(p, &used);
      if (used != p.size()) v = -1;
    } catch (const std::exception&) {
      v = -1;
    }
    if (v < 0 || v > 100) throw InputError("--penetrations: '" + p + "' is not a percentage 0..100");
    if (std::find(c.penetrations.begin(), c.penetrations.end(), v) == c.penetrations.end()) c.penetrations.push_back(v);
  }
  std::sort(c.penetrations.begin(), c.penetrations.end());
  if (c.penetrations.empty()) throw InputError("--penetrations: give at least one");
  c.seeds.clear();
  for (int i = 0; i < o.seeds; ++i) c.seeds.push_back(o.first_seed + i);
  for (const auto& spec : o.models) {
    SweepModel m;
    const auto eq = spec.find('=');
    m.path = eq == std::string::npos ? spec : spec.substr(eq + 1);
    m.name = eq == std::string::npos ? std::filesystem::path(spec).stem().string() : spec.substr(0, eq);
    if (!std::filesystem::is_regular_file(m.path)) throw InputError(m.path, 0, "", "--model: no such model file");
    // Loaded once here so a bad file stops the sweep before any run (each child would fail on it).
    (void)load_model(m.path);
    m.path = std::filesystem::absolute(m.path).string();
    for (const auto& other : c.models) {
      if (other.name == m.name) throw InputError("--model: two models named '" + m.name + "' (use NAME=FILE)");
    }
    c.models.push_back(m);
  }
  if (!o.fleet_weights.empty() && o.fleet.empty()) throw InputError("--fleet-weights needs --fleet CATALOG");
  if (!o.fleet.empty()) {
    SweepModel m;
    const auto eq = o.fleet.find('=');
    m.name = eq == std::string::npos ? "fleet" : o.fleet.substr(0, eq);
    m.catalog = std::filesystem::absolute(eq == std::string::npos ? o.fleet : o.fleet.substr(eq + 1));
    m.weights = split_weight_specs(o.fleet_weights);
    // Every road takes a fleet (the ring and the bottleneck through study/road_drivers.h, the
    // others through run_scenario) but the platoon, which replays one car behind one lead.
    for (const auto& sc : c.scenarios) {
      if (sc == "platoon") {
        throw InputError("--fleet: a fleet of makes drives a user's scenario (--sumocfg FILE --from-type T), the ring, the "
                         "bottleneck or the onramp, not the platoon (--scenarios): a platoon replays one car");
      }
    }
    if (!is_valid_sweep_name(m.name) || m.name == kHumanModel) {
      throw InputError("--fleet " + o.fleet + ": name the fleet with letters, digits, '_', '-', '.' (NAME=CATALOG; not 'human')");
    }
    for (const auto& other : c.models) {
      if (other.name == m.name) throw InputError("--fleet: a --model is named '" + m.name + "' too (use --fleet NAME=CATALOG)");
    }
    (void)fleet_entries(read_fleet_catalog(m.catalog, m.weights));  // every bad catalog, weight or model file before a run
    c.models.push_back(m);
  }
  if (!o.no_sumo_acc) c.models.push_back({kSumoAccModel, ""});
  if (c.models.empty()) throw InputError("no models: give --model files or leave SUMO's ACC in (no --no-sumo-acc)");
  c.out_dir = o.config.out_dir;
  c.trajectories = !o.no_trajectories;
  c.safety.mode = parse_safety(o.safety);
  c.set_speed_from_road = o.set_speed == "road";
  return c;
}

std::string find_plot_script(const std::string& given) {
  if (!given.empty()) return given;
#ifdef RACER_SCRIPTS_DIR
  const std::filesystem::path p = std::filesystem::path(RACER_SCRIPTS_DIR) / "plot_sweep.py";
  if (std::filesystem::exists(p)) return p.string();
#endif
  return "";
}

void report(const SweepConfig& c, const std::string& plot_script) {
  const auto csv = c.out_dir / "runs.csv";
  const auto rows = read_results(csv, c);
  write_sweep_report(c, rows, read_make_results(c.out_dir / "makes.csv", c));
  std::cerr << "racer-sumo sweep: report " << (c.out_dir / "report.md").string() << " (" << rows.size() << " runs)\n";
  const std::string script = find_plot_script(plot_script);
  if (script.empty() || script == "none") return;
  if (!find_executable("/usr/bin/python3")) {
    std::cerr << "racer-sumo sweep: no /usr/bin/python3, plots skipped (scripts/plot_sweep.py " << c.out_dir.string() << ")\n";
    return;
  }
  ChildProcess plot({"/usr/bin/python3", script, c.out_dir.string()}, c.out_dir / "plot.log");
  const auto status = plot.wait_for(std::chrono::minutes(10));
  if (status != 0) std::cerr << "racer-sumo sweep: the plot script failed, see " << (c.out_dir / "plot.log").string() << "\n";
  else std::cerr << "racer-sumo sweep: plots in " << (c.out_dir / "plots").string() << "\n";
}

// The user's scenario is read once here, so that a missing file, a broken one or a --from-type it
// does not define is an error before any run starts (exit 2), not one failed run per job.
void check_user_scenario(const SweepConfig& c) {
  UserScenarioOptions uo;
  uo.work_dir = c.out_dir / "work" / "check";
  const UserScenario sc = read_user_scenario(c.sumocfg, uo);
  if (!sc.defines(c.from_type)) {
    throw InputError(sc.config.string(), 0, "", "--from-type " + c.from_type + ": the scenario defines no such vType (defined: " +
                                                    sc.defined_types_text() + ")");
  }
  if (sc.is_distribution(c.from_type)) throw InputError("--from-type " + c.from_type + " is a vTypeDistribution; name one of its vTypes");
  std::error_code ec;
  std::filesystem::remove_all(uo.work_dir, ec);
}

int run_sweep_cmd(const SweepCliOptions& o) {
  const SweepConfig c = build_config(o);
  std::filesystem::create_directories(c.out_dir);
  const auto csv = c.out_dir / "runs.csv";
  if (!o.job.empty()) {
    const SweepJob job = parse_job(o.job, &c);
    nlohmann::json fleet;
    ResultRow row{job, run_sweep_job(c, job, &fleet)};
    const std::string fingerprint = config_fingerprint(c, job.scenario, job.model);
    // The makes' rows first: a row in runs.csv says its job's make rows are there too.
    append_make_results(c.out_dir / "makes.csv", fingerprint, make_rows(job, fleet));
    append_result(csv, fingerprint, row);
    return 0;
  }
  const auto all = sweep_jobs(c);
  if (!c.sumocfg.empty() && !o.report_only) check_user_scenario(c);
  if (o.report_only) {
    report(c, o.plot_script);
    return 0;
  }
  repair_results(csv);  // a row cut off by a kill: the run is redone
  std::set<std::string> done;
  for (const auto& r : read_results(csv, c)) done.insert(r.job.key());
  std::vector<SweepJob> todo;
  for (const auto& j : all) {
    if (!done.count(j.key())) todo.push_back(j);
  }
  if (o.dry_run) {
    // Each line starts in our directory, so relative --out and model paths mean the same there.
    const std::string cd = "cd " + shell_quote(std::filesystem::current_path().string()) + " &&";
    for (const auto& j : todo) {
      std::string line = cd;
      for (const auto& a : child_argv(j.key())) line += " " + shell_quote(a);
      std::cout << line << "\n";
    }
    return 0;
  }
  const int workers = o.jobs > 0 ? o.jobs : std::max(1u, std::thread::hardware_concurrency());
  std::cerr << "racer-sumo sweep: " << all.size() << " runs, " << (all.size() - todo.size()) << " already in "
            << csv.string() << ", " << todo.size() << " to do on " << workers << " workers\n";
  const auto logs = c.out_dir / "logs";
  std::filesystem::create_directories(logs);
  struct Running {
    SweepJob job;
    ChildProcess proc;
    std::chrono::steady_clock::time_point start;
  };
  std::deque<SweepJob> queue(todo.begin(), todo.end());
  std::vector<Running> running;
  std::vector<std::string> failed;
  std::size_t finished = 0;
  const auto t0 = std::chrono::steady_clock::now();
  while (!queue.empty() || !running.empty()) {
    while (!queue.empty() && static_cast<int>(running.size()) < workers) {
      SweepJob j = queue.front();
      queue.pop_front();
      std::string name = j.key();
      std::replace(name.begin(), name.end(), ':', '_');
      const auto log = logs / (name + ".log");
      std::error_code ec;
      std::filesystem::remove(log, ec);
      running.push_back({j, ChildProcess(child_argv(j.key()), log), std::chrono::steady_clock::now()});
    }
    bool any = false;
    for (std::size_t i = 0; i < running.size();) {
      auto status = running[i].proc.exit_status();
      if (!status) {
        ++i;
        continue;
      }
      any = true;
      ++finished;
      const auto now = std::chrono::steady_clock::now();
      const double took = std::chrono::duration<double>(now - running[i].start).count();
      const double elapsed = std::chrono::duration<double>(now - t0).count();
      const double eta = elapsed / static_cast<double>(finished) * static_cast<double>(todo.size() - finished);
      const auto& j = running[i].job;
      char line[256];
      std::snprintf(line, sizeof(line), "[%zu/%zu] %s %s %d%% seed %d %s in %.1f s; elapsed %s, ETA %s", finished,
                    todo.size(), j.scenario.c_str(), j.model.c_str(), j.penetration, j.seed,
                    *status == 0 ? "done" : "FAILED", took, duration_text(elapsed).c_str(), duration_text(eta).c_str());
      std::cerr << line << "\n";
      if (*status != 0) {
        std::string name = j.key();
        std::replace(name.begin(), name.end(), ':', '_');
        failed.push_back(j.key() + " (exit " + std::to_string(*status) + ", log " + (logs / (name + ".log")).string() + ")");
      }
      running.erase(running.begin() + static_cast<std::ptrdiff_t>(i));
    }
    if (!any) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  std::error_code ec;
  std::filesystem::remove_all(c.out_dir / "work", ec);  // the runs' scenario folders (each run empties its own)
  report(c, o.plot_script);
  if (!failed.empty()) {
    std::cerr << "racer-sumo sweep: " << failed.size() << " runs failed (rerun the sweep to retry them):\n";
    for (const auto& f : failed) std::cerr << "  " << f << "\n";
    return 1;
  }
  return 0;
}

const Subcommand kSweep{"sweep", "ACC-penetration study: scenario x model x penetration x seed, parallel and resumable",
                        [](CLI::App& app) {
  auto o = std::make_shared<SweepCliOptions>();
  auto& c = o->config;
  app.add_option("--model", o->models, "Model file, as NAME=FILE or FILE (name = file stem); repeat for several")
      ->take_all();
  app.add_option("--fleet", o->fleet,
                 "[NAME=]CATALOG.json (racer-train catalog): a fleet of car makes as one model column (named fleet "
                 "by default), as in run --fleet: each equipped vehicle becomes one make, drawn from its id and the "
                 "seed; the report breaks interventions, hand-overs and fuel down by make (makes.csv). On a user's scenario "
                 "(--sumocfg), the onramp, the ring and the bottleneck (not the platoon)");
  app.add_option("--fleet-weights", o->fleet_weights, "ID=W[,ID=W...]: the makes' weights (default 1 each; 0 leaves a make out)")
      ->take_all();
  app.add_flag("--no-sumo-acc", o->no_sumo_acc, "Leave out SUMO's built-in ACC (the reference model, named sumo-acc)");
  app.add_option("--out", c.out_dir, "Output folder: runs.csv, aggregate.csv, string_stability.csv, report.md, plots/")
      ->required();
  app.add_option("--scenarios", o->scenarios, "Comma-separated: ring, bottleneck, platoon, onramp (with --sumocfg: "
                                              "only those named here besides the user's)")
      ->capture_default_str()
      ->each([o](const std::string&) { o->scenarios_given = true; });
  app.add_option("--sumocfg", c.sumocfg, "A user's SUMO scenario to sweep (named by its file stem); never modified");
  app.add_option("--from-type", c.from_type, "With --sumocfg: the vType whose departing vehicles are equipped (a share "
                                             "switched to a copy driven by each model, or to SUMO's ACC)");
  app.add_option("--scenario-end", c.scenario_end_s, "With --sumocfg: stop each run here, s (0: the configuration's end)")
      ->check(CLI::Range(0.0, 1e7))->capture_default_str();
  app.add_option("--scenario-warmup", c.scenario_warmup_s, "With --sumocfg: the traffic statistics count from here, s")
      ->check(CLI::Range(0.0, 1e7))->capture_default_str();
  app.add_option("--onramp-lanes", c.onramp_lanes, "On-ramp motorway lanes")->check(CLI::Range(1, 6))->capture_default_str();
  app.add_option("--onramp-demand", c.onramp_demand, "On-ramp motorway demand, veh/h")->check(CLI::Range(1.0, 20000.0))->capture_default_str();
  app.add_option("--onramp-ramp-demand", c.onramp_ramp_demand, "On-ramp ramp demand, veh/h")
      ->check(CLI::Range(0.0, 5000.0))->capture_default_str();
  app.add_option("--onramp-duration", c.onramp_duration_s, "On-ramp run length, s")->check(CLI::Range(1.0, 1e6))->capture_default_str();
  app.add_option("--onramp-warmup", c.onramp_warmup_s, "On-ramp statistics start here, s")->check(CLI::Range(0.0, 1e6))->capture_default_str();
  app.add_option("--penetrations", o->penetrations, "Comma-separated percentages of equipped vehicles")->capture_default_str();
  app.add_option("--seeds", o->seeds, "Number of seeds (first-seed, first-seed + 1, ...)")
      ->check(CLI::Range(1, 100000))->capture_default_str();
  app.add_option("--first-seed", o->first_seed, "First seed")->check(CLI::Range(0, 1000000))->capture_default_str();
  app.add_option("--jobs", o->jobs, "Parallel runs (0: one per core)")->check(CLI::Range(0, 1024))->capture_default_str();
  app.add_flag("--dry-run", o->dry_run, "Print one shell command per run still to do (GNU parallel, Slurm arrays) and exit");
  app.add_flag("--report-only", o->report_only, "Only aggregate runs.csv into the report (after an external run)");
  app.add_option("--job", o->job, "Run one job scenario:model:penetration:seed and append its row (what workers run)");
  app.add_option("--plot-script", o->plot_script, "scripts/plot_sweep.py to run after the report ('none': skip)");
  app.add_flag("--no-trajectories", o->no_trajectories, "Keep no trajectory CSVs (time-space diagrams)");
  app.add_option("--human-model", c.human_model, "SUMO car-following model of the human drivers")
      ->check(CLI::IsMember({"Krauss", "IDM", "EIDM"}))->capture_default_str();
  app.add_option("--sigma", c.sigma, "Human driver imperfection (> 0: stochastic)")->check(CLI::Range(0.0, 1.0))->capture_default_str();
  app.add_option("--backend", c.backend, "libsumo or libtraci")->check(CLI::IsMember({"libsumo", "libtraci"}))->capture_default_str();
  app.add_option("--netconvert", c.netconvert, "SUMO's network builder")->capture_default_str();
  add_safety_options(app, o->safety, c.safety);
  add_set_speed_option(app, o->set_speed);
  app.add_option("--step-length", c.step_length, "Simulation step, s")->check(CLI::Range(0.001, 10.0))->capture_default_str();
  app.add_option("--ring-vehicles", c.ring_vehicles, "Vehicles on the ring")->check(CLI::Range(2, 10000))->capture_default_str();
  app.add_option("--ring-length", c.ring_length_m, "Ring circumference, m")->check(CLI::Range(40.0, 1e6))->capture_default_str();
  app.add_option("--ring-duration", c.ring_duration_s, "Ring run length, s")->check(CLI::Range(1.0, 1e6))->capture_default_str();
  app.add_option("--ring-perturb-decel", c.ring_perturb_decel, "Ring: how hard vehicle v00 brakes at 20 s, m/s^2")
      ->check(CLI::Range(0.0, 10.0))->capture_default_str();
  app.add_option("--ring-perturb-for", c.ring_perturb_s, "Ring: how long it brakes, s")->check(CLI::Range(0.0, 60.0))->capture_default_str();
  app.add_option("--bottleneck-duration", c.bottleneck_duration_s, "Bottleneck run length, s")
      ->check(CLI::Range(1.0, 1e6))->capture_default_str();
  app.add_option("--bottleneck-warmup", c.bottleneck_warmup_s, "Bottleneck statistics start here, s")
      ->check(CLI::Range(0.0, 1e6))->capture_default_str();
  app.add_option("--bottleneck-demand", c.bottleneck_demand, "Bottleneck inflow, veh/h")
      ->check(CLI::Range(1.0, 20000.0))->capture_default_str();
  app.add_option("--bottleneck-length", c.bottleneck_length_m, "Bottleneck road length, m")->capture_default_str();
  app.add_option("--neck-start", c.bottleneck_neck_start_m, "Where the slow section starts, m")->capture_default_str();
  app.add_option("--neck-end", c.bottleneck_neck_end_m, "Where it ends, m")->capture_default_str();
  app.add_option("--platoon-followers", c.platoon_followers, "Followers behind the platoon's leader")
      ->check(CLI::Range(1, 10000))->capture_default_str();
  app.add_option("--platoon-duration", c.platoon_duration_s, "Platoon run length, s (the leader dips at 20 s)")
      ->check(CLI::Range(30.0, 1e6))->capture_default_str();
  return std::function<int()>([o] { return run_sweep_cmd(*o); });
}, 40};

}  // namespace
}  // namespace racer::sumo::cli
