// Steps per second of `racer-sumo run` on a scenario with about 1000 vehicles in the network: the
// built-in on-ramp motorway, 3 lanes, 16 km, filled at t = 0 (OnRampSpec::initial_density) and fed
// by its flows, all vehicles of vType "human" (SUMO's Krauss). Side by side in one process:
//   SUMO alone      the bare loop: Simulation.step() and nothing else;
//   run, no fleet   run_scenario without models (its own per-step bookkeeping: departures, arrivals);
//   run, OVRV       run_scenario with every car driven by OVRV (--control human=ovrv.json);
// with libsumo; then the same OVRV run over libtraci with subscriptions (the default) and with one
// round trip per read (what racer did before), on a smaller fill (libtraci is far slower).
// Each libsumo measurement is repeated --rounds times, interleaved, and the median reported (the
// machine is shared: a ratio within one round is what to compare).
//   bench_run [--steps N] [--vehicles N] [--rounds N] [--only alone|ovrv]   (--only: for a profiler)
#include <chrono>
#include <cstdio>
#include <cstring>
#include <algorithm>
#include <filesystem>
#include <string>
#include <vector>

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

double bare_sumo(const Road& road, const std::filesystem::path& dir, int steps, std::size_t& in_network) {
  SessionOptions so;
  so.config_file = road.scenario.config_file;
  so.work_dir = dir;
  so.step_length_s = 0.1;
  Session session(so);
  session.step();  // inserts the placed vehicles
  in_network = session.api().vehicle_ids().size();
  const auto t0 = std::chrono::steady_clock::now();
  for (int k = 0; k < steps; ++k) session.step();
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  session.close();
  return steps / wall;
}

double run(const Road& road, const std::filesystem::path& dir, const std::filesystem::path& model, BackendKind backend,
           bool subscriptions, int steps, nlohmann::json* metrics = nullptr) {
  ScenarioRunOptions o;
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
  return static_cast<double>(r.steps) / r.wall_s;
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
    const double x = only == "alone" ? bare_sumo(road, dir / "alone", steps, in_network)
                                     : run(road, dir / "ovrv", model, BackendKind::kLibsumo, true, steps);
    std::printf("%s: %.0f steps/s\n", only.c_str(), x);
    std::error_code ec;
    std::filesystem::remove_all(dir, ec);
    return 0;
  }
  std::vector<double> alone, bookkeeping, ovrv, ratio;
  for (int r = 0; r < rounds; ++r) {
    alone.push_back(bare_sumo(road, dir / "alone", steps, in_network));
    bookkeeping.push_back(run(road, dir / "nofleet", "", BackendKind::kLibsumo, true, steps));
    nlohmann::json m;
    ovrv.push_back(run(road, dir / "ovrv", model, BackendKind::kLibsumo, true, steps, &m));
    controlled = m.value("controlled_vehicles", std::size_t{0});
    ratio.push_back(ovrv.back() / alone.back());
  }
  std::printf("racer-sumo run, on-ramp motorway (3 lanes, 16 km) with %zu vehicles in the network after the first step,\n"
              "%d steps of 0.1 s, libsumo, median of %d interleaved rounds\n", in_network, steps, rounds);
  std::printf("  SUMO alone (bare loop)          %8.0f steps/s\n", median(alone));
  std::printf("  run without a fleet             %8.0f steps/s   %.2fx SUMO alone\n", median(bookkeeping), median(bookkeeping) / median(alone));
  std::printf("  run, every car OVRV-controlled  %8.0f steps/s   %.2fx SUMO alone (per round:", median(ovrv), median(ovrv) / median(alone));
  for (double x : ratio) std::printf(" %.2f", x);
  std::printf("; %zu controlled vehicles)\n", controlled);
  std::fflush(stdout);
  // libtraci: a smaller fill, since every step is a socket exchange.
  const int small = std::max(50, vehicles / 10), tsteps = std::max(50, steps / 3);
  const Road road_small = build(dir / "road_small", small, 0.1 * (tsteps + 10));
  std::vector<double> with_subs, without, gain;
  for (int r = 0; r < rounds; ++r) {
    without.push_back(run(road_small, dir / "traci_calls", model, BackendKind::kLibtraci, false, tsteps));
    with_subs.push_back(run(road_small, dir / "traci_subs", model, BackendKind::kLibtraci, true, tsteps));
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
