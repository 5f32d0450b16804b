// The virtual ACC test track: the hidden follower law, its simulation behind the lead car
// (synth_lead.h) and the measurement noise, and the track's assembly and summary. Everything that
// reaches the output is computed with IEEE-754 operations that are exactly specified (+, -, *, /,
// sqrt, floor, frexp, ldexp; deterministic.h), so one seed gives the same bits with any compiler,
// libm or CPU (assuming no FMA contraction, which ISO C++ mode disables in GCC).
#include "data/synth.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <stdexcept>
#include <utility>

#include "common/error.h"
#include "data/deterministic.h"
#include "data/synth_lead.h"
#include "eval/integrator.h"

// Fused multiply-adds round differently from a multiply then an add. GCC does not contract in ISO
// C++ mode (-std=c++20); Clang does unless told not to, here.
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#endif

namespace racer {
namespace {

using synth::det_exp;
using synth::kDtOut;
using synth::kDtSim;
using synth::kRowsPerSecond;
using synth::kSubsteps;
using synth::LeadCar;
using synth::Rng;

// The noise's random streams of a seed, one per gap setting (the lead has its own, synth_lead.cpp).
constexpr std::uint64_t kNoiseStream = 0x4E4F4953ULL;  // "NOIS"
// The follower's ACC computes its command at 20 Hz (radar-rate control loops run at 10-50 Hz) and
// holds it; delay and actuator lag act on that held command at the integration step.
constexpr int kControlSubsteps = 5;

// ---------------------------------------------------------------------------------------------
// The hidden law's pieces. Each is monotone increasing in its argument (see synth.h).

// u / (1 + (u/A)^4)^(1/4): linear near 0 (slope 1), approaches +-A smoothly; derivative
// (1 + x^4)^(-5/4) > 0. Flatter than tanh in the middle, as ACCs are linear in their normal range.
double soft_clip(double u, double limit) {
  const double x = u / limit;
  const double x2 = x * x;
  return u / std::sqrt(std::sqrt(1.0 + x2 * x2));
}

// Smooth minimum; d/da and d/db lie in (0, 1), so it preserves the monotonicity of both inputs.
double smooth_min(double a, double b, double width) {
  const double d = a - b;
  return 0.5 * (a + b - std::sqrt(d * d + width * width));
}

// Initial follower spacing: the one where the command is zero (the law is increasing in s), so the
// run starts at rest in equilibrium rather than with a start-up transient.
double equilibrium_spacing(const HiddenAccLaw& law, double v) {
  double lo = law.s_floor_m;
  double hi = law.eta + law.tau * v + 200.0;
  for (int i = 0; i < 200 && hi - lo > 1e-12; ++i) {
    const double mid = 0.5 * (lo + hi);
    (hidden_law_command(law, mid, v, 0.0) < 0.0 ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

std::size_t row_count(double duration_s) {
  return static_cast<std::size_t>(std::floor(duration_s * kRowsPerSecond + 1e-9));
}

void reserve_rows(Trajectory& tr, std::size_t n) {
  tr.t.reserve(n);
  tr.vl.reserve(n);
  tr.v.reserve(n);
  tr.s.reserve(n);
}

void record(Trajectory& tr, std::size_t k, double vl, double v, double s) {
  // k / 10 (not k * 0.1) is the double nearest to the intended time, so times print exactly.
  tr.t.push_back(static_cast<double>(k) / kRowsPerSecond);
  tr.vl.push_back(vl);
  tr.v.push_back(v);
  tr.s.push_back(s);
}

// The follower under the hidden law, integrated at 0.01 s and recorded every 0.1 s.
void simulate_hidden(const HiddenAccLaw& law, LeadCar& lead, std::size_t rows, Trajectory& out) {
  constexpr double kDtControl = kDtSim * kControlSubsteps;
  const auto delay_ticks = static_cast<std::size_t>(std::floor(law.delay_s / kDtControl + 0.5));
  // Exact discretisation of the first-order lag for a command held over the step.
  const double lag_gain = 1.0 - det_exp(-kDtSim / law.lag_s);
  double v = lead.speed();
  double s = equilibrium_spacing(law, v);
  double a = hidden_law_command(law, s, v, lead.speed() - v);
  std::vector<double> pending(std::max<std::size_t>(delay_ticks, 1), a);  // commands in flight
  std::size_t head = 0;
  double applied = a;
  for (std::size_t k = 0; k < rows; ++k) {
    record(out, k, lead.speed(), v, s);
    if (k + 1 == rows) break;
    for (int i = 0; i < kSubsteps; ++i) {
      if (i % kControlSubsteps == 0) {  // a control tick: sense, compute, queue the command
        const double command = hidden_law_command(law, s, v, lead.speed() - v);
        applied = command;
        if (delay_ticks > 0) {
          applied = pending[head];
          pending[head] = command;
          head = (head + 1) % pending.size();
        }
      }
      a += lag_gain * (applied - a);
      const double lead_distance = lead.step();
      double v_next = v + a * kDtSim;
      if (v_next < 0.0) {
        v_next = 0.0;
        a = std::max(a, 0.0);
      }
      s += lead_distance - 0.5 * (v + v_next) * kDtSim;
      v = v_next;
      if (!(s > 0.0)) {
        // The law is designed never to reach the lead; this is a generator bug, not user input.
        throw std::logic_error("synth: the hidden-law follower reached the lead at t = " +
                               std::to_string(static_cast<double>(k) * kDtOut));
      }
    }
  }
}

// The follower under a known OVRV law, stepped exactly as the evaluator does.
void simulate_ovrv(const OvrvParams& p, LeadCar& lead, std::size_t rows, Trajectory& out) {
  double v = lead.speed();
  double s = p.eta + p.tau * v;
  for (std::size_t k = 0; k < rows; ++k) {
    if (!(s > 0.0)) {
      throw InputError("synth options", 0, "ovrv_law",
                       "the OVRV follower reaches spacing " + std::to_string(s) + " m at t = " +
                           std::to_string(static_cast<double>(k) / kRowsPerSecond) +
                           " s; choose parameters that follow the lead safely");
    }
    const double vl = lead.speed();
    record(out, k, vl, v, s);
    if (k + 1 == rows) break;
    const double a = ovrv_acceleration(p.k1, p.k2, p.eta, p.tau, s, v, vl - v);
    for (int i = 0; i < kSubsteps; ++i) lead.step();
    integrate_step(Integrator::kPaperEuler, kDtOut, a, vl, lead.speed(), s, v);
  }
}

// AR(1) noise with the given marginal sd: x_k = rho x_{k-1} + sd sqrt(1 - rho^2) e_k, started in
// its stationary distribution. GPS errors drift slowly, so they are correlated in time.
class Ar1 {
 public:
  Ar1(double sd, double rho) : sd_(sd), rho_(rho), innovation_(sd * std::sqrt(1.0 - rho * rho)) {}
  double next(Rng& rng) {
    const double e = rng.normal();
    x_ = started_ ? rho_ * x_ + innovation_ * e : sd_ * e;
    started_ = true;
    return x_;
  }

 private:
  double sd_, rho_, innovation_;
  double x_ = 0.0;
  bool started_ = false;
};

Trajectory add_noise(const Trajectory& clean, const SynthOptions& o) {
  Rng rng(o.seed, kNoiseStream + (o.setting == GapSetting::kMin ? 0 : 1));
  const double rho = o.noise_corr_s > 0.0 ? det_exp(-kDtOut / o.noise_corr_s) : 0.0;
  Ar1 lead_noise(o.noise_speed_mps, rho), speed_noise(o.noise_speed_mps, rho), gap_noise(o.noise_spacing_m, rho);
  Trajectory noisy = clean;
  for (std::size_t k = 0; k < noisy.size(); ++k) {
    noisy.vl[k] += lead_noise.next(rng);
    noisy.v[k] += speed_noise.next(rng);
    noisy.s[k] += gap_noise.next(rng);
  }
  return noisy;
}

void check_option(bool ok, const std::string& field, const std::string& message) {
  if (!ok) throw InputError("synth options", 0, field, message);
}

void validate(const SynthOptions& o) {
  check_option(std::isfinite(o.duration_s) && o.duration_s >= 1.0 && o.duration_s <= 86400.0, "duration_s",
               "must be between 1 s and 86400 s (one day)");
  check_option(std::isfinite(o.noise_speed_mps) && o.noise_speed_mps >= 0.0 && o.noise_speed_mps <= 10.0,
               "noise_speed_mps", "must be between 0 and 10 m/s");
  check_option(std::isfinite(o.noise_spacing_m) && o.noise_spacing_m >= 0.0 && o.noise_spacing_m <= 10.0,
               "noise_spacing_m", "must be between 0 and 10 m");
  check_option(std::isfinite(o.noise_corr_s) && o.noise_corr_s >= 0.0 && o.noise_corr_s <= 3600.0,
               "noise_corr_s", "must be between 0 (white noise) and 3600 s");
  if (o.ovrv_law) {
    const OvrvParams& p = *o.ovrv_law;
    check_option(std::isfinite(p.k1) && std::isfinite(p.k2) && std::isfinite(p.eta) && std::isfinite(p.tau),
                 "ovrv_law", "parameters must be finite");
  }
}

nlohmann::json summary_json(const TrackSummary& t) {
  return {{"rows", t.rows},
          {"duration_s", t.duration_s},
          {"spacing_mean_m", t.spacing_mean_m},
          {"spacing_min_m", t.spacing_min_m},
          {"spacing_max_m", t.spacing_max_m},
          {"speed_mean_mps", t.speed_mean_mps},
          {"accel_sd_mps2", t.accel_sd_mps2},
          {"median_time_gap_s", t.median_time_gap_s}};
}

}  // namespace

std::string to_string(GapSetting setting) { return setting == GapSetting::kMin ? "min" : "max"; }

GapSetting parse_gap_setting(const std::string& name) {
  if (name == "min") return GapSetting::kMin;
  if (name == "max") return GapSetting::kMax;
  throw InputError("gap setting '" + name + "' is not known: use 'min' (short time gap) or 'max' (long)");
}

std::string to_string(LeadProtocol protocol) {
  switch (protocol) {
    case LeadProtocol::kOscillatory:
      return "oscillatory";
    case LeadProtocol::kLowSpeedSteps:
      return "low_speed_steps";
    case LeadProtocol::kHighSpeedSteps:
      return "high_speed_steps";
    case LeadProtocol::kDips:
      return "dips";
  }
  return "unknown";
}

HiddenAccLaw hidden_law(GapSetting setting) {
  HiddenAccLaw law;  // delay, lag, limits and cruise are the vehicle's, the same in both settings
  if (setting == GapSetting::kMin) {
    // Short gap: stiff gap keeping and strong damping, as commercial ACCs at their closest setting.
    law.tau = 1.0;
    law.eta = 3.5;
    law.k1 = 0.10;
    law.k2 = 0.50;
    law.gap_soft_m = 10.0;
    law.close_gain_m = 6.0;
    law.c_closing = 0.8;
  } else {
    // Long gap: softer gains (the paper's calibrated OVRV gains are lower at the maximum setting).
    law.tau = 2.1;
    law.eta = 4.5;
    law.k1 = 0.05;
    law.k2 = 0.32;
    law.gap_soft_m = 20.0;
    law.close_gain_m = 12.0;
    law.c_closing = 0.5;
  }
  return law;
}

double hidden_law_command(const HiddenAccLaw& law, double s, double v, double r) {
  const double e = s - law.eta - law.tau * v;
  double g = 0.0;
  if (e >= 0.0) {
    const double q = e / law.gap_soft_m;
    g = e / std::sqrt(1.0 + q * q);
  } else {
    g = e * (1.0 - e / law.close_gain_m);  // e (1 + |e|/close_gain_m)
  }
  const double closing = r < 0.0 ? r : 0.0;
  const double s_eff = std::max(s, law.s_floor_m);
  const double u_follow = law.k1 * g + law.k2 * r - law.c_closing * closing * closing / (2.0 * s_eff);
  const double u_cruise = law.k_cruise * (law.v_set - v);
  // Clip last, so the limits hold strictly whatever the smooth min does.
  const double u = smooth_min(u_follow, u_cruise, law.smooth_min_width);
  return soft_clip(u, u >= 0.0 ? law.a_max : law.b_max);
}

nlohmann::json hidden_law_json(const HiddenAccLaw& law) {
  return {{"tau_s", law.tau},
          {"eta_m", law.eta},
          {"k1_per_s2", law.k1},
          {"k2_per_s", law.k2},
          {"gap_soft_m", law.gap_soft_m},
          {"close_gain_m", law.close_gain_m},
          {"c_closing", law.c_closing},
          {"s_floor_m", law.s_floor_m},
          {"a_max_mps2", law.a_max},
          {"b_max_mps2", law.b_max},
          {"v_set_mps", law.v_set},
          {"k_cruise_per_s", law.k_cruise},
          {"smooth_min_width_mps2", law.smooth_min_width},
          {"delay_s", law.delay_s},
          {"lag_s", law.lag_s}};
}

SynthResult generate_synth(const SynthOptions& options) {
  validate(options);
  const std::size_t rows = row_count(options.duration_s);
  SynthResult result;
  Trajectory& clean = result.clean;
  const std::string law_name = options.ovrv_law ? std::string("ovrv") : to_string(options.setting) + "_gap";
  clean.source = "synth:" + law_name + ":seed=" + std::to_string(options.seed);
  clean.dt = kDtOut;
  reserve_rows(clean, rows);

  LeadCar lead(options.seed);  // depends on the seed only: both settings see the same lead
  nlohmann::json follower;
  if (options.ovrv_law) {
    simulate_ovrv(*options.ovrv_law, lead, rows, clean);
    const OvrvParams& p = *options.ovrv_law;
    follower = {{"law", "ovrv"},
                {"params", {{"k1", p.k1}, {"k2", p.k2}, {"eta", p.eta}, {"tau", p.tau}}},
                {"integrator", "paper"},  // racer::to_string(kPaperEuler); eval/ is not linked into data/
                {"dt_s", kDtOut}};
  } else {
    const HiddenAccLaw law = hidden_law(options.setting);
    simulate_hidden(law, lead, rows, clean);
    follower = {{"law", "hidden"},
                {"formula",
                 "e = s - eta - tau v; g = e/sqrt(1+(e/gap_soft)^2) (e>=0), e(1+|e|/close_gain) (e<0); "
                 "u_follow = k1 g + k2 r - c_closing min(r,0)^2/(2 max(s,s_floor)); "
                 "u = smooth_min(u_follow, k_cruise (v_set - v)); command = u/(1+(u/A)^4)^(1/4), "
                 "A = a_max or b_max; applied after delay_s through a first-order lag lag_s"},
                {"params", hidden_law_json(law)},
                {"dt_sim_s", kDtSim},
                {"control_period_s", kDtSim * kControlSubsteps}};
  }
  result.blocks = lead.blocks(static_cast<double>(rows) / kRowsPerSecond);
  result.trajectory = options.noise ? add_noise(clean, options) : clean;
  if (options.noise) result.trajectory.source = clean.source + ":noisy";

  nlohmann::json blocks = nlohmann::json::array();
  for (const LeadBlock& b : result.blocks) {
    blocks.push_back({{"protocol", to_string(b.protocol)},
                      {"t_begin_s", b.t_begin_s},
                      {"t_end_s", b.t_end_s},
                      {"params", b.params}});
  }
  result.meta = {
      {"generator", "racer synth"},
      {"format_version", 1},
      {"seed", options.seed},
      {"setting", to_string(options.setting)},
      {"duration_s", options.duration_s},
      {"rows", rows},
      {"dt_s", kDtOut},
      {"follower", follower},
      {"lead",
       {{"driver", LeadCar::driver_json()}, {"blocks", blocks}}},
      {"noise",
       {{"enabled", options.noise},
        {"model", "AR(1) per recorded column, stationary from the first row"},
        {"speed_sd_mps", options.noise_speed_mps},
        {"spacing_sd_m", options.noise_spacing_m},
        {"corr_s", options.noise_corr_s}}},
      {"clean_summary", summary_json(summarize_track(clean))},
  };
  return result;
}

TrackSummary summarize_track(const Trajectory& tr) {
  TrackSummary out;
  out.rows = tr.size();
  const double nan = std::nan("");
  if (out.rows == 0) {
    out.spacing_mean_m = out.spacing_min_m = out.spacing_max_m = out.speed_mean_mps = nan;
    out.accel_sd_mps2 = out.median_time_gap_s = nan;
    return out;
  }
  out.duration_s = static_cast<double>(out.rows - 1) * tr.dt;
  double s_sum = 0.0, v_sum = 0.0;
  out.spacing_min_m = tr.s[0];
  out.spacing_max_m = tr.s[0];
  std::vector<double> gaps;
  gaps.reserve(out.rows);
  for (std::size_t k = 0; k < out.rows; ++k) {
    s_sum += tr.s[k];
    v_sum += tr.v[k];
    out.spacing_min_m = std::min(out.spacing_min_m, tr.s[k]);
    out.spacing_max_m = std::max(out.spacing_max_m, tr.s[k]);
    if (tr.v[k] > 1.0) gaps.push_back(tr.s[k] / tr.v[k]);  // a time gap means little near standstill
  }
  out.spacing_mean_m = s_sum / static_cast<double>(out.rows);
  out.speed_mean_mps = v_sum / static_cast<double>(out.rows);

  out.accel_sd_mps2 = nan;
  if (out.rows >= 3) {
    const std::size_t m = out.rows - 1;
    double mean = 0.0;
    for (std::size_t k = 0; k < m; ++k) mean += (tr.v[k + 1] - tr.v[k]) / tr.dt;
    mean /= static_cast<double>(m);
    double ss = 0.0;
    for (std::size_t k = 0; k < m; ++k) {
      const double d = (tr.v[k + 1] - tr.v[k]) / tr.dt - mean;
      ss += d * d;
    }
    out.accel_sd_mps2 = std::sqrt(ss / static_cast<double>(m - 1));
  }

  out.median_time_gap_s = nan;
  if (!gaps.empty()) {
    const std::size_t mid = gaps.size() / 2;
    std::nth_element(gaps.begin(), gaps.begin() + static_cast<std::ptrdiff_t>(mid), gaps.end());
    double median = gaps[mid];
    if (gaps.size() % 2 == 0) {
      median = 0.5 * (median + *std::max_element(gaps.begin(), gaps.begin() + static_cast<std::ptrdiff_t>(mid)));
    }
    out.median_time_gap_s = median;
  }
  return out;
}

}  // namespace racer
