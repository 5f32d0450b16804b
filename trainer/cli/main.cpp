// racer-train: learn, calibrate and evaluate car-following models of ACC vehicles.
#include <string_view>

#include <CLI/CLI.hpp>

#include "cli/cli_common.h"
#include "cli/subcommand.h"

int main(int argc, char** argv) {
  using namespace racer::cli;
  CLI::App app{
      "racer-train: learn rational car-following models of ACC vehicles from trajectory data.\n"
      "Pipeline: synth (or your CSV) -> calibrate (OVRV/IDM/Gipps, Ceres) -> train (NN/PINN/RACER)\n"
      "          -> evaluate (closed loop) -> compare; drive the model in SUMO with racer-sumo.\n"
      "Run 'racer-train <command> --help' for the options of one command."};
  app.require_subcommand(1);
  app.set_version_flag("--version", "racer-train 0.1.0");
  return run_subcommands(app, subcommands(), "racer-train", argc, argv, [argc, argv] {
    for (int i = 1; i + 1 < argc; ++i)
      if (std::string_view(argv[i]) == "--json" && std::string_view(argv[i + 1]) == "-") reserve_stdout_for_json();
  });
}
