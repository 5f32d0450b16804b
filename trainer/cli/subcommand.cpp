#include "cli/subcommand.h"

#include <algorithm>
#include <exception>
#include <iostream>
#include <utility>

#include "common/error.h"

namespace racer::cli {

std::vector<SubcommandEntry>& subcommands() {
  // A function-local static: the Subcommand objects of other files register during static
  // initialisation, in no defined order relative to this file's globals.
  static std::vector<SubcommandEntry> list;
  return list;
}

Subcommand::Subcommand(std::string name, std::string description, Setup setup, int order) {
  subcommands().push_back({std::move(name), std::move(description), std::move(setup), order});
}

int run_subcommands(CLI::App& app, std::vector<SubcommandEntry>& entries, std::string_view tool, int argc,
                    char** argv, const std::function<void()>& before_run) {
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
  if (before_run) before_run();
  try {
    return run ? run() : 1;
  } catch (const racer::InputError& e) {
    std::cerr << tool << ": error: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << tool << ": error: " << e.what() << "\n";
    return 1;
  }
}

}  // namespace racer::cli
