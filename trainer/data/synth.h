#pragma once
// The built-in data: a deterministic virtual ACC test track, so that the demo and the tests need no
// outside data. A lead car drives the four protocols of Gunter et al. (2020) - oscillatory,
// low-speed steps, high-speed steps, dips - and a follower obeys a hidden ACC law that is nonlinear
// but rational (da/ds >= 0, da/dv <= 0, da/dr >= 0 wherever differentiable), saturated, with a
// reaction delay and an actuator lag. Recorded values carry GPS-like (time-correlated) noise.
//
// For calibration tests the follower can instead obey a known OVRV law exactly (ovrv_law), stepped
// with the project's closed-loop integrator, so a calibration on the noise-free output must recover
// the parameters to rounding.
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "data/trajectory.h"
#include "models/ovrv.h"

namespace racer {

enum class GapSetting { kMin, kMax };
std::string to_string(GapSetting setting);
GapSetting parse_gap_setting(const std::string& name);  // "min" | "max"; InputError otherwise

// The lead's driving protocols (Gunter et al. 2020), cycled in blocks.
enum class LeadProtocol { kOscillatory, kLowSpeedSteps, kHighSpeedSteps, kDips };
std::string to_string(LeadProtocol protocol);  // "oscillatory", "low_speed_steps", ...

struct SynthOptions {
  std::uint64_t seed = 0;
  GapSetting setting = GapSetting::kMin;
  // About the paper's 10 min per setting, twice over; 1 s .. 86400 s. Rows: floor(10 duration_s),
  // at t = 0, 0.1, 0.2, ... s.
  double duration_s = 1200.0;
  bool noise = true;            // false: the noise-free truth
  double noise_speed_mps = 0.05;   // std of the speed noise
  double noise_spacing_m = 0.10;   // std of the spacing noise
  double noise_corr_s = 1.0;       // AR(1) correlation time; 0 = white
  // Set: the follower obeys exactly a = ovrv_acceleration(...) (no delay, lag or saturation),
  // stepped with integrate_step(kPaperEuler) at the recording step, starting at s = eta + tau v.
  // `setting` then only selects the noise stream.
  std::optional<OvrvParams> ovrv_law;
};

// The hidden follower law of the virtual test track (one parameter set per gap setting).
//   e  = s - eta - tau v                                   gap error to the constant-time-gap policy
//   g  = e / sqrt(1 + (e/gap_soft_m)^2)        for e >= 0  large gaps are not chased hard
//      = e (1 + |e| / close_gain_m)            for e <  0  a short gap is corrected superlinearly
//   u_follow = k1 g + k2 r - c_closing max(0,-r)^2 / (2 max(s, s_floor_m))  (kinematic braking need)
//   u_cruise = k_cruise (v_set - v)                                          (cruise speed cap)
//   u        = smooth_min(u_follow, u_cruise; smooth_min_width)
//   command  = clip(u),  clip(u) = u / (1 + (u/A)^4)^(1/4),  A = a_max (u >= 0) or b_max (u < 0)
// Every piece is monotone in the right direction, so the command is rational; the vehicle applies
// it after delay_s (reaction) through a first-order lag of time constant lag_s (actuator).
struct HiddenAccLaw {
  double tau = 1.0;           // s, time gap of the spacing policy
  double eta = 3.5;           // m, standstill gap
  double k1 = 0.10;           // 1/s^2, gap-error gain
  double k2 = 0.50;           // 1/s, relative-speed gain
  double gap_soft_m = 10.0;   // m, scale where positive gap errors start to saturate
  double close_gain_m = 6.0;  // m, scale of the superlinear response to negative gap errors
  double c_closing = 0.8;     // weight of the kinematic braking need r^2/(2s) when closing
  double s_floor_m = 1.0;     // m, keeps r^2/(2s) finite
  double a_max = 1.6;         // m/s^2, comfort acceleration limit (asymptote of the clip)
  double b_max = 3.5;         // m/s^2, comfort deceleration limit (asymptote of the clip)
  double v_set = 33.5;        // m/s, cruise set speed
  double k_cruise = 0.3;      // 1/s, cruise speed-error gain
  double smooth_min_width = 0.1;  // m/s^2, width of the smooth min (0 would be a hard min)
  double delay_s = 0.25;      // s, reaction delay of the command
  double lag_s = 0.40;        // s, actuator (first-order) time constant
};
HiddenAccLaw hidden_law(GapSetting setting);
// The commanded acceleration (before delay and lag) at state (s, v, r = vl - v).
double hidden_law_command(const HiddenAccLaw& law, double s, double v, double r);
nlohmann::json hidden_law_json(const HiddenAccLaw& law);  // for the meta file

// One protocol block of the lead's schedule, [t_begin_s, t_end_s) in recorded time.
struct LeadBlock {
  LeadProtocol protocol = LeadProtocol::kOscillatory;
  double t_begin_s = 0.0;
  double t_end_s = 0.0;
  nlohmann::json params;  // the block's random parameters (levels, period, dips, ...)
};

struct SynthResult {
  Trajectory trajectory;  // noisy if options.noise, else identical to `clean`
  Trajectory clean;       // the noise-free truth
  std::vector<LeadBlock> blocks;
  nlohmann::json meta;  // hidden-law parameters, options, seed, blocks, for the record
};

// Same options -> bit-identical output, on any machine (own RNG, own normal sampler and own
// transcendental functions: only IEEE-exact operations +,-,*,/,sqrt reach the output).
// InputError (field named) for out-of-range options, or an OVRV law whose follower hits the lead.
SynthResult generate_synth(const SynthOptions& options);

// The statistics synth prints per file (and that the real data README tabulates).
struct TrackSummary {
  std::size_t rows = 0;
  double duration_s = 0.0;        // (rows - 1) dt
  double spacing_mean_m = 0.0;
  double spacing_min_m = 0.0;
  double spacing_max_m = 0.0;
  double speed_mean_mps = 0.0;    // follower
  double accel_sd_mps2 = 0.0;     // sample sd of diff(v)/dt, the follower
  double median_time_gap_s = 0.0; // median of s/v over rows with v > 1 m/s (NaN if none)
};
TrackSummary summarize_track(const Trajectory& trajectory);

}  // namespace racer
