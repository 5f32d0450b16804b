#pragma once
// The built-in data: a deterministic virtual ACC test track, so that the demo and the tests need no
// outside data. A lead car drives the four protocols of Gunter et al. (2020) - oscillatory,
// low-speed steps, high-speed steps, dips - and a follower obeys a hidden ACC law that is nonlinear
// but rational (da/ds >= 0, da/dv <= 0, da/dr >= 0 wherever differentiable), saturated, with a
// reaction delay and an actuator lag. Recorded values carry GPS-like (time-correlated) noise.
#include <cstdint>
#include <string>

#include <nlohmann/json.hpp>

#include "data/trajectory.h"

namespace racer {

enum class GapSetting { kMin, kMax };
std::string to_string(GapSetting setting);
GapSetting parse_gap_setting(const std::string& name);  // "min" | "max"; InputError otherwise

struct SynthOptions {
  std::uint64_t seed = 0;
  GapSetting setting = GapSetting::kMin;
  double duration_s = 1200.0;   // about the paper's 10 min per setting, twice over
  bool noise = true;            // false: the noise-free truth
  double noise_speed_mps = 0.05;   // std of the speed noise
  double noise_spacing_m = 0.10;   // std of the spacing noise
  double noise_corr_s = 1.0;       // AR(1) correlation time; 0 = white
};

struct SynthResult {
  Trajectory trajectory;
  nlohmann::json meta;  // hidden-law parameters and options, for the record
};

// Same options -> bit-identical output, on any machine (own RNG, no std:: distributions).
SynthResult generate_synth(const SynthOptions& options);

}  // namespace racer
