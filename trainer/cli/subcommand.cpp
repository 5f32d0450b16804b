#include "cli/subcommand.h"

#include <algorithm>
#include <exception>
#include <filesystem>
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
  // CLI11's own errors (a missing or unreadable file, a value its validators reject, an unknown
  // option) are bad input like any InputError: the same "<tool>: error:" line, and exit status 2
  // instead of CLI11's per-error codes (105, 106, ...). --help and --version stay 0.
  app.failure_message([tool = std::string(tool)](const CLI::App* a, const CLI::Error& e) {
    return tool + ": error: " + CLI::FailureMessage::simple(a, e);
  });
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == static_cast<int>(CLI::ExitCodes::Success) ? 0 : 2;
  }
  if (before_run) before_run();
  try {
    return run ? run() : 1;
  } catch (const racer::InputError& e) {
    std::cerr << tool << ": error: " << e.what() << "\n";
    return 2;
  } catch (const std::filesystem::filesystem_error& e) {
    // A path the user named cannot be used (e.g. an output folder under a regular file): bad input,
    // and what() names the path.
    std::cerr << tool << ": error: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << tool << ": error: " << e.what() << "\n";
    return 1;
  }
}

}  // namespace racer::cli
