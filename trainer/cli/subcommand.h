#pragma once
// A racer-train or racer-sumo subcommand is one file: an options struct, a setup function that
// declares its CLI11 options, and a run function. A static Subcommand object registers it with the
// tool's main.cpp, so adding a subcommand touches no other file (the CLI11 subcommand examples'
// shape). Both tools share this registry and the dispatch (run_subcommands), so they parse, report
// errors and exit the same way; each executable's registry holds only the commands linked into it.
#include <functional>
#include <string>
#include <string_view>
#include <vector>

#include <CLI/CLI.hpp>

namespace racer::cli {

struct Subcommand {
  // setup declares the options on `app` (already created with name and description) and returns the
  // function to run after parsing; that function returns the process exit code.
  using Setup = std::function<std::function<int()>(CLI::App& app)>;
  Subcommand(std::string name, std::string description, Setup setup, int order);
};

struct SubcommandEntry {
  std::string name;
  std::string description;
  Subcommand::Setup setup;
  int order;  // position in --help, so the pipeline order shows: synth, calibrate, train, evaluate...
};

std::vector<SubcommandEntry>& subcommands();

// The body of a tool's main(): adds `entries` to `app` as subcommands in `order`, parses argv
// (--help/--version: printed, exit code 0; any other CLI11 parse error, e.g. a missing file or a
// value out of range: exit code 2), then runs the chosen command and returns its exit code. An
// InputError or std::filesystem::filesystem_error it throws is exit code 2, any other
// std::exception 1; errors are printed to stderr as "<tool>: error: <what>". before_run, when given,
// runs after a successful parse and before the command (racer-train's "--json -" stdout switch).
int run_subcommands(CLI::App& app, std::vector<SubcommandEntry>& entries, std::string_view tool, int argc,
                    char** argv, const std::function<void()>& before_run = {});

}  // namespace racer::cli
