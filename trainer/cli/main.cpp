// racer-train: learn, calibrate and evaluate car-following models of ACC vehicles.
#include <algorithm>
#include <iostream>
#include <string_view>

#include <CLI/CLI.hpp>

#include "cli/cli_common.h"
#include "cli/subcommand.h"
#include "common/error.h"

namespace racer::cli {

std::vector<SubcommandEntry>& subcommands() {
  static std::vector<SubcommandEntry> list;
  return list;
}

Subcommand::Subcommand(std::string name, std::string description, Setup setup, int order) {
  subcommands().push_back({std::move(name), std::move(description), std::move(setup), order});
}

}  // namespace racer::cli

int main(int argc, char** argv) {
  using namespace racer::cli;
  CLI::App app{
      "racer-train: learn rational car-following models of ACC vehicles from trajectory data.\n"
      "Pipeline: synth (or your CSV) -> calibrate (OVRV/IDM/Gipps, Ceres) -> train (NN/PINN/RACER)\n"
      "          -> evaluate (closed loop) -> compare; drive the model in SUMO with racer-sumo.\n"
      "Run 'racer-train <command> --help' for the options of one command."};
  app.require_subcommand(1);
  app.set_version_flag("--version", "racer-train 0.1.0");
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
  for (int i = 1; i + 1 < argc; ++i)
    if (std::string_view(argv[i]) == "--json" && std::string_view(argv[i + 1]) == "-") reserve_stdout_for_json();
  try {
    return run ? run() : 1;
  } catch (const racer::InputError& e) {
    std::cerr << "racer-train: error: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "racer-train: error: " << e.what() << "\n";
    return 1;
  }
}
