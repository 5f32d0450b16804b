// Steps per second of `racer-sumo run` on a scenario with about 1000 vehicles in the network: the
// built-in on-ramp motorway, 3 lanes, 16 km, filled at t = 0 (OnRampSpec::initial_density) and fed
// by its flows, all vehicles of vType "human" (SUMO's Krauss). Side by side in one process:
//   SUMO alone      the bare loop: Simulation.step() and nothing else;
//   run, no fleet   run_scenario without models (its own per-step bookkeeping: departures, arrivals);
//   run, OVRV       run_scenario with every car driven by OVRV (--control human=ovrv.json), with the
//                   safety layer (run's default) and without it;
// with libsumo; then the same OVRV run over libtraci with subscriptions (the default) and with one
// round trip per read (what racer did before), on a smaller fill (libtraci is far slower).
// Each measurement is repeated --rounds times, interleaved, and the median reported. libsumo runs in
// this process, so its runs are also measured in this process's CPU time, which other jobs on a
// shared machine disturb far less than the wall clock (the libtraci runs spend most of their time in
// the sumo server and are measured by the wall clock only).
//   bench_run [--steps N] [--vehicles N] [--rounds N] [--only alone|ovrv]   (--only: for a profiler)
#include <chrono>
#include <cstdio>
#include <cstring>
#include <algorithm>
#include <filesystem>
#include <string>
#include <vector>

#include <time.h>
#include <unistd.h>

#include "models/ovrv.h"
#include "runtime/model_file.h"
#include "sim/scenario.h"
#include "sim/session.h"
#include "study/scenario_run.h"

namespace {

using namespace racer;
using namespace racer::sumo;

struct Road {
  Scenario scenario;
  std::size_t placed = 0;
};

Road build(const std::filesystem::path& dir, int vehicles, double duration_s) {
  OnRampSpec spec;
  spec.lanes = 3;
  spec.upstream_m = 12000.0;
  spec.downstream_m = 4000.0;
  spec.main_vehicles_per_hour = 5400.0;
  spec.ramp_vehicles_per_hour = 600.0;
  spec.duration_s = duration_s;
  // vehicles / (3 lanes x ~16 km)
  spec.initial_density_veh_per_km = vehicles / (3.0 * (spec.upstream_m + spec.downstream_m) / 1000.0);
  VehicleTypeSpec human;
  human.id = "human";
  human.car_follow_model = "Krauss";
  human.sigma = 0.5;
  Road r;
  r.scenario = build_onramp(dir, spec, human);
  r.placed = static_cast<std::size_t>(vehicles);
  return r;
}

double cpu_now() {
  timespec ts{};
  ::clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

struct Rate {
  double wall = 0.0, cpu = 0.0;  // steps per second of wall clock / of CPU time
};

Rate bare_sumo(const Road& road, const std::filesystem::path& dir, int steps, std::size_t& in_network) {
  SessionOptions so;
  so.config_file = road.scenario.config_file;
  so.work_dir = dir;
  so.step_length_s = 0.1;
  Session session(so);
  session.step();  // inserts the placed vehicles
  in_network = session.api().vehicle_ids().size();
  const auto t0 = std::chrono::steady_clock::now();
  const double c0 = cpu_now();
  for (int k = 0; k < steps; ++k) session.step();
  const double cpu = cpu_now() - c0;
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  session.close();
  return {steps / wall, steps / cpu};
}

Rate run(const Road& road, const std::filesystem::path& dir, const std::filesystem::path& model, BackendKind backend,
         bool subscriptions, int steps, nlohmann::json* metrics = nullptr, bool safety = true) {
  ScenarioRunOptions o;
  o.safety.mode = safety ? SafetyMode::kSumo : SafetyMode::kOff;  // run's default: on
  o.sumocfg = road.scenario.config_file;
  if (!model.empty()) o.fleet.push_back(load_fleet_entry("human", model));
  o.session.backend = backend;
  o.work_dir = dir;
  o.end_s = 0.1 * (steps + 1);
  o.warn = [](const std::string&) {};
  o.note = [](const std::string&) {};
  o.subscriptions = subscriptions;
  const ScenarioRunResult r = run_scenario(o);
  if (metrics) *metrics = r.metrics;
  return {static_cast<double>(r.steps) / r.wall_s, static_cast<double>(r.steps) / r.cpu_s};
}

}  // namespace

double median(std::vector<double> x) {
  std::sort(x.begin(), x.end());
  return x[x.size() / 2];
}

int main(int argc, char** argv) {
  int steps = 300, vehicles = 1000, rounds = 3;
  std::string only;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (std::strcmp(argv[i], "--steps") == 0) steps = std::atoi(argv[i + 1]);
    if (std::strcmp(argv[i], "--vehicles") == 0) vehicles = std::atoi(argv[i + 1]);
    if (std::strcmp(argv[i], "--rounds") == 0) rounds = std::max(1, std::atoi(argv[i + 1]));
    if (std::strcmp(argv[i], "--only") == 0) only = argv[i + 1];
  }
  const auto dir = std::filesystem::temp_directory_path() / ("racer_bench_run_" + std::to_string(::getpid()));
  const auto model = dir / "ovrv.json";
  std::filesystem::create_directories(dir);
  save_model(model, OvrvModel({0.1, 0.8, 5.0, 1.2}), nlohmann::json::object(), Overwrite::kYes);
  const Road road = build(dir / "road", vehicles, 0.1 * (steps + 10));
  std::size_t in_network = 0, controlled = 0;
  if (!only.empty()) {
    const Rate x = only == "alone" ? bare_sumo(road, dir / "alone", steps, in_network)
                                   : run(road, dir / "ovrv", model, BackendKind::kLibsumo, true, steps);
    std::printf("%s: %.0f steps/s (%.0f per CPU second)\n", only.c_str(), x.wall, x.cpu);
    if (only != "alone") {
      nlohmann::json m;
      run(road, dir / "ovrv2", model, BackendKind::kLibsumo, true, steps, &m);
      std::printf("  of the loop's %.2f s wall, %.2f s in the controllers\n", m["wall_time_s"].get<double>(),
                  m["controller_wall_s"].get<double>());
    }
    std::error_code ec;
    std::filesystem::remove_all(dir, ec);
    return 0;
  }
  // Per round, in order: SUMO alone, run without a fleet, run with OVRV (safety on), the same off.
  std::vector<std::vector<Rate>> rates(4);
  for (int r = 0; r < rounds; ++r) {
    rates[0].push_back(bare_sumo(road, dir / "alone", steps, in_network));
    rates[1].push_back(run(road, dir / "nofleet", "", BackendKind::kLibsumo, true, steps));
    nlohmann::json m;
    rates[2].push_back(run(road, dir / "ovrv", model, BackendKind::kLibsumo, true, steps, &m));
    controlled = m.value("controlled_vehicles", std::size_t{0});
    rates[3].push_back(run(road, dir / "ovrv_off", model, BackendKind::kLibsumo, true, steps, nullptr, false));
  }
  auto med = [&](int i, bool cpu) {
    std::vector<double> x;
    for (const Rate& r : rates[i]) x.push_back(cpu ? r.cpu : r.wall);
    return median(x);
  };
  std::printf("racer-sumo run, on-ramp motorway (3 lanes, 16 km) with %zu vehicles in the network after the first step,\n"
              "%d steps of 0.1 s, libsumo, median of %d interleaved rounds; steps per second of wall clock and of CPU time\n",
              in_network, steps, rounds);
  const char* names[4] = {"SUMO alone (bare loop)", "run without a fleet", "run, every car OVRV-controlled", "  the same, --safety off"};
  for (int i = 0; i < 4; ++i) {
    std::printf("  %-32s %7.0f wall %7.0f CPU", names[i], med(i, false), med(i, true));
    if (i > 0) {
      std::printf("   %.2fx SUMO alone (CPU; per round:", med(i, true) / med(0, true));
      for (int r = 0; r < rounds; ++r) std::printf(" %.2f", rates[i][static_cast<std::size_t>(r)].cpu / rates[0][static_cast<std::size_t>(r)].cpu);
      std::printf(")");
    }
    if (i == 2) std::printf(" %zu controlled, --safety sumo", controlled);
    std::printf("\n");
  }
  std::fflush(stdout);
  // libtraci: a smaller fill, since every step is a socket exchange.
  const int small = std::max(50, vehicles / 10), tsteps = std::max(50, steps / 3);
  const Road road_small = build(dir / "road_small", small, 0.1 * (tsteps + 10));
  std::vector<double> with_subs, without, gain;
  for (int r = 0; r < rounds; ++r) {
    without.push_back(run(road_small, dir / "traci_calls", model, BackendKind::kLibtraci, false, tsteps).wall);
    with_subs.push_back(run(road_small, dir / "traci_subs", model, BackendKind::kLibtraci, true, tsteps).wall);
    gain.push_back(with_subs.back() / without.back());
  }
  std::printf("libtraci, %d vehicles, every car OVRV-controlled, %d steps, median of %d interleaved rounds\n", small, tsteps, rounds);
  std::printf("  one round trip per read (before)  %8.0f steps/s\n", median(without));
  std::printf("  subscriptions (now)               %8.0f steps/s   %.2fx (per round:", median(with_subs), median(with_subs) / median(without));
  for (double x : gain) std::printf(" %.2f", x);
  std::printf(")\n");
  std::error_code ec;
  std::filesystem::remove_all(dir, ec);
  return 0;
}
