#pragma once
// Readers for the trajectory CSVs users have. All of them validate as they read: required columns,
// numeric fields, NaN/inf, a monotone uniform time step and plausible ranges. Every rejection is an
// InputError naming the file, the 1-based line and the column. What users' tools commonly write is
// accepted: CRLF line endings, a UTF-8 BOM, trailing blank lines, extra columns (ignored).
//
// Formats (detected from the header):
//   pair      time_s,lead_speed_mps,follower_speed_mps,spacing_m
//   platoon3  time_s,v0_mps,v1_mps,v2_mps,gap01_m,gap12_m
//   openacc   the JRC OpenACC CSV: Time,Speed1,IVS1,Speed2,IVS2,...,SpeedN (metadata lines before
//             the header are skipped; IVSi is the spacing from vehicle i to vehicle i+1)
#include <filesystem>
#include <string>

#include "data/trajectory.h"

namespace racer {

enum class CsvFormat { kPair, kPlatoon3, kOpenAcc };
std::string to_string(CsvFormat format);

struct ReadOptions {
  double dt_tolerance_s = 0.005;   // allowed |step - nominal step|; nominal = the first step
  double max_speed_mps = 70.0;     // plausibility: 252 km/h
  double max_spacing_m = 1000.0;   // plausibility
  double min_spacing_m = 0.0;      // spacing must be > this (0 = vehicles touching is rejected)
};

CsvFormat detect_format(const std::filesystem::path& path);

// Any format; for multi-vehicle files `link` chooses the pair (0 = leader -> first follower).
Trajectory read_trajectory(const std::filesystem::path& path, const ReadOptions& options = {}, int link = 0);

// platoon3 or openacc files (a pair file is a platoon of one follower).
Platoon read_platoon(const std::filesystem::path& path, const ReadOptions& options = {});

// The text reader behind the file readers, for tests and in-memory data: `name` is used in errors.
Platoon parse_platoon_text(const std::string& text, const std::string& name, const ReadOptions& options = {});
Trajectory parse_trajectory_text(const std::string& text, const std::string& name, const ReadOptions& options = {},
                                 int link = 0);

// Writes the pair format (what synth writes); values to 1e-6. Implemented in writers.cpp.
std::string format_pair_csv(const Trajectory& trajectory);

}  // namespace racer
