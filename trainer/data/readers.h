#pragma once
// Readers for the trajectory CSVs users have. All of them validate as they read: required columns
// (present once), numeric fields, NaN/inf, a strictly increasing uniform time step (|step - first
// step| <= dt_tolerance_s), at least 3 rows, plausible ranges and, per link, that the lead and
// follower columns are not swapped. Every rejection is an InputError naming the file, the 1-based
// line and the column. What users' tools commonly write is accepted: CRLF or CR line endings, a
// UTF-8 BOM, blank and '#' comment lines, spaces around fields, double-quoted fields, a leading '+',
// extra columns and any column order (columns are found by name; unused ones are never parsed).
//
// Formats (detected from the header):
//   pair      time_s,lead_speed_mps,follower_speed_mps,spacing_m
//   platoon3  time_s,v0_mps,v1_mps,v2_mps,gap01_m,gap12_m
//   openacc   the JRC OpenACC CSV (e.g. ZalaZONE): key,value metadata lines (Date, Vehicle_order,
//             Number_of_vehicles, ACC, Distance_setting) before the header
//             Time,Speed1,E1,N1,Lon1,Lat1,Alt1,Speed2,...,SpeedN,...,IVS1,...,IVS(N-1).
//             SpeedK is vehicle K's speed (m/s, 1 = leader), IVSK the spacing from vehicle K to K+1
//             (m). Link L reads Speed(L+1), Speed(L+2), IVS(L+1); the platoon is the chain from
//             vehicle 1 as far as SpeedK+1 and IVSK exist. Raw files have holes (empty fields): in
//             unused columns they are ignored, in used ones they are rejected (fill or cut first).
// Units: s, m/s, m. Trajectory::dt is the mean step. Source = the path.
#include <cstddef>
#include <filesystem>
#include <string>
#include <vector>

#include "data/trajectory.h"

namespace racer {

enum class CsvFormat { kPair, kPlatoon3, kOpenAcc };
std::string to_string(CsvFormat format);

struct ReadOptions {
  double dt_tolerance_s = 0.005;   // allowed |step - nominal step|; nominal = the first step
  double max_speed_mps = 70.0;     // plausibility: 252 km/h
  double max_spacing_m = 1000.0;   // plausibility
  double min_spacing_m = 0.0;      // spacing must be > this (0 = vehicles touching is rejected)
  // GNSS Doppler speeds of a car at standstill scatter around zero; negative speeds down to
  // -standstill_noise_mps are that noise and are clipped to 0, anything below is rejected.
  double standstill_noise_mps = 0.3;
  // Reject a link whose spacing changes are explained clearly better by (v - vl) than by (vl - v):
  // its lead and follower columns are swapped (see check_kinematics below).
  bool check_kinematics = true;
};

CsvFormat detect_format(const std::filesystem::path& path);

// Any format; for multi-vehicle files `link` chooses the pair (0 = leader -> first follower).
Trajectory read_trajectory(const std::filesystem::path& path, const ReadOptions& options = {}, int link = 0);

// platoon3 or openacc files (a pair file is a platoon of one follower).
Platoon read_platoon(const std::filesystem::path& path, const ReadOptions& options = {});

// One platoon from the pair files of its links, in platoon order: file i's follower is file i+1's
// leader (e.g. the per-follower files of one OpenACC run, cut from the source at slightly different
// times). Consecutive files are aligned by the vehicle they share: the row offset, within
// +-max_offset_rows, at which file i's follower speed matches file i+1's leader speed (RMS at most
// tolerance_mps over an overlap of at least half the shorter file); then every file is cut to the
// rows all of them cover. An InputError names the two files that do not chain, or a step that differs.
struct PlatoonChain {
  Platoon platoon;                    // source "a.csv,b.csv,...", t from 0
  std::vector<std::size_t> first_row; // platoon row k is row k + first_row[i] of file i
  std::vector<std::size_t> file_rows; // rows of each file
};
PlatoonChain read_platoon_chain(const std::vector<std::filesystem::path>& files, const ReadOptions& options = {},
                                int max_offset_rows = 100, double tolerance_mps = 0.02);

// The text reader behind the file readers, for tests and in-memory data: `name` is used in errors.
Platoon parse_platoon_text(const std::string& text, const std::string& name, const ReadOptions& options = {});
Trajectory parse_trajectory_text(const std::string& text, const std::string& name, const ReadOptions& options = {},
                                 int link = 0);

// The swapped leader/follower check. Spacing obeys ds/dt = vl - v, so over windows of about 1 s
// (at least one step) the spacing change ds is compared with the integral R of (vl - v):
// rms_as_given = RMS of (ds - R)/T, rms_swapped = RMS of (ds + R)/T, in m/s, and
// ratio = rms_swapped / rms_as_given. Correctly labelled data gives ratio well above 1 (1.056 at
// the lowest, median 12.6, over the 391 links of the shared real data); swapped columns give about
// 1/ratio (0.045-0.053 for three CATS platoon sheet-21 pieces whose labels are evidently reversed); near 1 the
// data carries too little relative speed to tell either way. Readers reject a link when
// ratio < kSwappedRatio.
struct KinematicCheck {
  double rms_as_given = 0.0;
  double rms_swapped = 0.0;
  double ratio = 1.0;
  std::size_t windows = 0;
  bool looks_swapped() const;
};
inline constexpr double kSwappedRatio = 0.5;
KinematicCheck check_kinematics(const Trajectory& trajectory);

// Writes the pair format (what synth writes); values to 1e-6. Implemented in writers.cpp.
std::string format_pair_csv(const Trajectory& trajectory);

}  // namespace racer
