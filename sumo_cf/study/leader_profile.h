#pragma once
// The scripted leader of a platoon study: a speed per simulation step, either a built-in
// disturbance or the lead vehicle of a trajectory file (whose followers then serve as reference).
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "data/trajectory.h"

namespace racer::sumo {

enum class Disturbance { kSinusoid, kStep, kDip };
Disturbance parse_disturbance(const std::string& name);  // "sinusoid" | "step" | "dip"
std::string to_string(Disturbance d);

struct DisturbanceSpec {
  Disturbance kind = Disturbance::kSinusoid;
  double base_speed = 20.0;  // m/s, held during the warm-up
  double amplitude = 4.0;    // m/s: sinusoid amplitude, step size (down), dip depth
  double period_s = 20.0;    // sinusoid period
  double rate = 1.5;         // m/s^2: how fast the dip brakes and recovers (the step is instant)
  double hold_s = 5.0;       // dip: time at the bottom
  double start_s = 30.0;     // disturbance starts here
  double duration_s = 120.0; // total
};

struct LeaderProfile {
  std::string source;          // "builtin:sinusoid(...)" or the file path
  double dt = 0.1;
  std::vector<double> speed;   // speed[k] at row k (k = 0 is the initial state)
  std::optional<Platoon> reference;  // the real platoon when read from a file
  // From a file: the first row that lies in the test split (the last 10 %, data/dataset.h) of every
  // link the reference was read from, i.e. a row no model trained on any link's training or
  // validation split has seen; 0 for a built-in profile.
  std::size_t test_from = 0;
  double duration_s() const { return speed.empty() ? 0.0 : dt * static_cast<double>(speed.size() - 1); }
};

LeaderProfile builtin_profile(const DisturbanceSpec& spec, double dt);

// Any trajectory file racer reads (pair, platoon3, OpenACC): the leader's speed column, and the
// file as reference. Its time step must equal `dt` (SUMO's step) so rows and steps coincide.
LeaderProfile profile_from_file(const std::filesystem::path& path, double dt);
// Several pair files: the links of one platoon in platoon order (read_platoon_chain), e.g. the
// per-follower files of one OpenACC run; one file: profile_from_file.
LeaderProfile profile_from_files(const std::vector<std::filesystem::path>& paths, double dt);

// Rows [from, end) of a profile (and of its reference), e.g. from test_from for a replay of the test
// part. InputError if fewer than 2 rows remain.
LeaderProfile slice_profile(const LeaderProfile& profile, std::size_t from);

}  // namespace racer::sumo
