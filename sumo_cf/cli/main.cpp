// racer-sumo: drive racer's car-following models in SUMO (platoon, ring, bottleneck, onramp, run, sweep).
#include <CLI/CLI.hpp>

#include "cli/common.h"

int main(int argc, char** argv) {
  using namespace racer::sumo::cli;
  CLI::App app{
      "racer-sumo: drive car-following models written by racer-train in SUMO.\n"
      "  platoon     N followers behind a scripted leader (built-in disturbance or a real lead trajectory)\n"
      "  ring        Sugiyama's ring road: do stop-and-go waves appear?\n"
      "  bottleneck  a road with a slower section: what throughput?\n"
      "  onramp      a multi-lane motorway with an on-ramp merge\n"
      "  run         drive the ACC cars of any SUMO scenario (.sumocfg): a fleet of models, penetration\n"
      "  sweep       ACC-penetration study over scenarios, penetration rates, models and seeds\n"
      "All but sweep write metrics.json and vehicles.csv (fuel, CO2) into --out, sweep a report.\n"
      "Run 'racer-sumo <command> --help'."};
  app.require_subcommand(1);
  app.set_version_flag("--version", "racer-sumo 0.1.0");
  return run_subcommands(app, subcommands(), "racer-sumo", argc, argv);
}
