#pragma once
// A racer-train subcommand is one file: an options struct, a setup function that declares its
// CLI11 options, and a run function. A static Subcommand object registers it with main.cpp, so
// adding a subcommand touches no other file (the CLI11 subcommand examples' shape).
#include <functional>
#include <string>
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

}  // namespace racer::cli
