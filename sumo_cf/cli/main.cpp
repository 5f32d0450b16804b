// racer-sumo: drive racer's car-following models in SUMO (platoon, ring, bottleneck, sweep).
#include <algorithm>
#include <iostream>

#include <CLI/CLI.hpp>

#include "cli/common.h"
#include "common/error.h"

int main(int argc, char** argv) {
  using namespace racer::sumo::cli;
  CLI::App app{
      "racer-sumo: drive car-following models written by racer-train in SUMO.\n"
      "  platoon     N followers behind a scripted leader (built-in disturbance or a real lead trajectory)\n"
      "  ring        Sugiyama's ring road: do stop-and-go waves appear?\n"
      "  bottleneck  a road with a slower section: what throughput?\n"
      "  sweep       ACC-penetration study over scenarios, penetration rates, models and seeds\n"
      "The first three write trajectory.csv and metrics.json into --out, sweep a report.\n"
      "Run 'racer-sumo <command> --help'."};
  app.require_subcommand(1);
  app.set_version_flag("--version", "racer-sumo 0.1.0");
  auto& entries = subcommands();
  std::sort(entries.begin(), entries.end(), [](const auto& a, const auto& b) { return a.order < b.order; });
  std::function<int()> run;
  for (auto& entry : entries) {
    CLI::App* sub = app.add_subcommand(entry.name, entry.description);
    auto run_fn = entry.setup(*sub);
    sub->callback([&run, run_fn] { run = run_fn; });
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  try {
    return run ? run() : 1;
  } catch (const racer::InputError& e) {
    std::cerr << "racer-sumo: error: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "racer-sumo: error: " << e.what() << "\n";
    return 1;
  }
}
