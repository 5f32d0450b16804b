// racer-sumo: drive racer's car-following models in SUMO (platoon, ring, bottleneck, sweep).
#include <CLI/CLI.hpp>

#include "cli/common.h"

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
  return run_subcommands(app, subcommands(), "racer-sumo", argc, argv);
}
