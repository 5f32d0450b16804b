// racer-train synth: writes the built-in virtual ACC test track (data/synth.h) as CSV files, so the
// whole pipeline can be tried without outside data.
#include <charconv>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <string>
#include <system_error>
#include <vector>

#include "cli/cli_common.h"
#include "cli/subcommand.h"
#include "common/atomic_file.h"
#include "common/error.h"
#include "data/readers.h"
#include "data/synth.h"

namespace racer::cli {
namespace {

struct SynthCliOptions {
  std::string out_dir;
  std::string seed = "0";  // text: CLI11 wraps "-1" and saturates 2^64 when it converts to uint64
  double duration_s = 1200.0;
  std::string setting = "both";
  bool force = false;
};

struct OutputFiles {
  std::filesystem::path noisy, clean, meta;
};

OutputFiles files_for(const std::filesystem::path& dir, GapSetting setting) {
  const std::string stem = "synth_" + to_string(setting) + "_gap";
  return {dir / (stem + ".csv"), dir / (stem + "_clean.csv"), dir / (stem + ".meta.json")};
}

void print_table(const std::vector<std::pair<std::string, TrackSummary>>& rows) {
  char line[256];
  std::snprintf(line, sizeof line, "%-24s %6s %11s %13s %12s %12s %11s %9s %16s\n", "file", "rows", "duration_s",
                "spacing_mean", "spacing_min", "spacing_max", "speed_mean", "accel_sd", "median_time_gap");
  std::cout << line;
  for (const auto& [name, t] : rows) {
    std::snprintf(line, sizeof line, "%-24s %6zu %11s %13s %12s %12s %11s %9s %16s\n", name.c_str(), t.rows,
                  fmt(t.duration_s, 1).c_str(), fmt(t.spacing_mean_m, 2).c_str(), fmt(t.spacing_min_m, 2).c_str(),
                  fmt(t.spacing_max_m, 2).c_str(), fmt(t.speed_mean_mps, 2).c_str(), fmt(t.accel_sd_mps2, 3).c_str(),
                  fmt(t.median_time_gap_s, 3).c_str());
    std::cout << line;
  }
  std::cout << "(spacing m, speed m/s of the follower, accel_sd of diff(v)/0.1 s in m/s^2, median time gap "
               "s/v in s)\n";
}

std::uint64_t parse_seed(const std::string& text) {
  std::uint64_t seed = 0;
  const char* end = text.data() + text.size();
  const auto res = std::from_chars(text.data(), end, seed);
  if (text.empty() || res.ec != std::errc() || res.ptr != end) {
    throw InputError("--seed must be a whole number from 0 to 18446744073709551615, not '" + text + "'");
  }
  return seed;
}

int run_synth(const SynthCliOptions& o) {
  std::vector<GapSetting> settings;
  if (o.setting == "both") {
    settings = {GapSetting::kMin, GapSetting::kMax};
  } else {
    settings = {parse_gap_setting(o.setting)};
  }
  const std::uint64_t seed = parse_seed(o.seed);
  const Overwrite overwrite = o.force ? Overwrite::kYes : Overwrite::kNo;
  const std::filesystem::path dir(o.out_dir);
  // Refuse before generating anything, so a refused run changes no file at all.
  for (GapSetting setting : settings) {
    const OutputFiles f = files_for(dir, setting);
    for (const auto& path : {f.noisy, f.clean, f.meta}) check_can_write(path, overwrite);
  }

  std::vector<std::pair<std::string, TrackSummary>> table;
  for (GapSetting setting : settings) {
    SynthOptions options;
    options.seed = seed;
    options.setting = setting;
    options.duration_s = o.duration_s;
    const SynthResult result = generate_synth(options);
    const OutputFiles f = files_for(dir, setting);
    write_file_atomically(f.noisy, format_pair_csv(result.trajectory), overwrite);
    write_file_atomically(f.clean, format_pair_csv(result.clean), overwrite);
    nlohmann::json meta = result.meta;
    meta["files"] = {{"noisy", f.noisy.filename().string()}, {"clean", f.clean.filename().string()}};
    write_file_atomically(f.meta, meta.dump(1) + "\n", overwrite);
    table.emplace_back(f.noisy.filename().string(), summarize_track(result.trajectory));
    table.emplace_back(f.clean.filename().string(), summarize_track(result.clean));
  }
  std::cout << "wrote the virtual ACC test track (seed " << o.seed << ") to " << dir.string() << "\n";
  print_table(table);
  return 0;
}

const Subcommand kSynth{
    "synth",
    "Write the built-in virtual ACC test track (a lead driving the four Gunter et al. protocols, a "
    "hidden rational ACC law following it) as CSV files",
    [](CLI::App& app) {
      auto o = std::make_shared<SynthCliOptions>();
      app.add_option("--out", o->out_dir,
                     "Folder for synth_<setting>_gap.csv (GPS-like noise), synth_<setting>_gap_clean.csv (the\n"
                     "noise-free truth) and synth_<setting>_gap.meta.json (hidden-law parameters, options, seed);\n"
                     "created if missing")
          ->required();
      app.add_option("--seed", o->seed,
                     "Random seed (0 .. 2^64-1); the same seed writes the same bytes on any machine")
          ->capture_default_str();
      app.add_option("--duration", o->duration_s, "Seconds of driving per gap setting (1 .. 86400)")
          ->check(CLI::Range(1.0, 86400.0))
          ->capture_default_str();
      app.add_option("--setting", o->setting,
                     "ACC gap setting: 'min' (short time gap, ~1.2 s), 'max' (long, ~2.3 s) or 'both'")
          ->check(CLI::IsMember({"min", "max", "both"}))
          ->capture_default_str();
      app.add_flag("--force", o->force, "Replace output files that already exist");
      return std::function<int()>([o] { return run_synth(*o); });
    },
    /*order=*/10};

}  // namespace
}  // namespace racer::cli
