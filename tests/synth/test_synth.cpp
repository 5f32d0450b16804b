// The virtual ACC test track: determinism, the hidden law's rationality, the gap settings, the
// noise model, safety, the lead protocols, the exact OVRV mode and the CSV round trip.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <map>
#include <numeric>
#include <vector>

#include "common/error.h"
#include "data/readers.h"
#include "data/synth.h"

namespace racer {
namespace {

SynthOptions options_for(std::uint64_t seed, GapSetting setting, double duration_s = 1200.0) {
  SynthOptions o;
  o.seed = seed;
  o.setting = setting;
  o.duration_s = duration_s;
  return o;
}

bool same_bits(const std::vector<double>& a, const std::vector<double>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0);
}

bool same_bits(const Trajectory& a, const Trajectory& b) {
  return same_bits(a.t, b.t) && same_bits(a.vl, b.vl) && same_bits(a.v, b.v) && same_bits(a.s, b.s);
}

// FNV-1a over the raw bits of every value: a fingerprint of the exact output.
std::uint64_t bits_hash(const Trajectory& tr) {
  std::uint64_t h = 1469598103934665603ULL;
  for (const auto* col : {&tr.t, &tr.vl, &tr.v, &tr.s}) {
    for (double x : *col) {
      std::uint64_t u = 0;
      std::memcpy(&u, &x, sizeof u);
      for (int i = 0; i < 8; ++i) {
        h ^= (u >> (8 * i)) & 0xFF;
        h *= 1099511628211ULL;
      }
    }
  }
  return h;
}

double mean(const std::vector<double>& x) { return std::accumulate(x.begin(), x.end(), 0.0) / x.size(); }

double sd(const std::vector<double>& x) {
  const double m = mean(x);
  double ss = 0.0;
  for (double v : x) ss += (v - m) * (v - m);
  return std::sqrt(ss / (x.size() - 1));
}

double lag1_autocorrelation(const std::vector<double>& x) {
  const double m = mean(x);
  double num = 0.0, den = 0.0;
  for (std::size_t i = 0; i < x.size(); ++i) {
    den += (x[i] - m) * (x[i] - m);
    if (i + 1 < x.size()) num += (x[i] - m) * (x[i + 1] - m);
  }
  return num / den;
}

std::vector<double> difference(const std::vector<double>& a, const std::vector<double>& b) {
  std::vector<double> d(a.size());
  for (std::size_t i = 0; i < a.size(); ++i) d[i] = a[i] - b[i];
  return d;
}

TEST(Synth, SameOptionsGiveIdenticalBitsAndOtherSeedsDiffer) {
  const SynthResult a = generate_synth(options_for(7, GapSetting::kMin));
  const SynthResult b = generate_synth(options_for(7, GapSetting::kMin));
  EXPECT_TRUE(same_bits(a.trajectory, b.trajectory));
  EXPECT_TRUE(same_bits(a.clean, b.clean));
  EXPECT_EQ(a.meta, b.meta);

  const SynthResult c = generate_synth(options_for(8, GapSetting::kMin));
  ASSERT_EQ(a.trajectory.size(), c.trajectory.size());
  std::size_t differing = 0;
  for (std::size_t k = 0; k < a.clean.size(); ++k) differing += a.clean.vl[k] != c.clean.vl[k];
  EXPECT_GT(differing, a.clean.size() * 9 / 10);  // a different lead profile, not a shifted copy
}

TEST(Synth, LeadDependsOnTheSeedOnlyAndNoiseOnTheSettingToo) {
  const SynthResult lo = generate_synth(options_for(3, GapSetting::kMin));
  const SynthResult hi = generate_synth(options_for(3, GapSetting::kMax));
  EXPECT_TRUE(same_bits(lo.clean.vl, hi.clean.vl));  // both settings follow the same lead
  EXPECT_FALSE(same_bits(lo.clean.v, hi.clean.v));
  const auto noise_lo = difference(lo.trajectory.vl, lo.clean.vl);
  const auto noise_hi = difference(hi.trajectory.vl, hi.clean.vl);
  EXPECT_FALSE(same_bits(noise_lo, noise_hi));
}

// A fingerprint of the exact output for seed 0. The generator uses only exactly-rounded IEEE
// operations, so this must hold on every platform; if the generator is changed on purpose, print
// the new value (the failure message shows it) and update it here.
TEST(Synth, OutputFingerprintIsStable) {
  const SynthResult r = generate_synth(options_for(0, GapSetting::kMin, 120.0));
  EXPECT_EQ(bits_hash(r.trajectory), 0xcf6f2f3076bf40f0ULL) << std::hex << "0x" << bits_hash(r.trajectory);
}

TEST(Synth, HiddenLawIsRationalEverywhere) {
  // Central differences at random states over (and beyond) everything the track visits, including
  // saturation, the cruise cap, closing at short gaps and standstill.
  std::uint64_t state = 12345;
  auto uniform = [&state](double lo, double hi) {
    state = state * 6364136223846793005ULL + 1442695040888963407ULL;
    return lo + (hi - lo) * (static_cast<double>(state >> 11) * 0x1.0p-53);
  };
  const double h = 1e-5;
  for (GapSetting setting : {GapSetting::kMin, GapSetting::kMax}) {
    const HiddenAccLaw law = hidden_law(setting);
    for (int i = 0; i < 20000; ++i) {
      const double s = uniform(0.2, 200.0), v = uniform(0.0, 45.0), r = uniform(-25.0, 15.0);
      const double dads = (hidden_law_command(law, s + h, v, r) - hidden_law_command(law, s - h, v, r)) / (2 * h);
      const double dadv = (hidden_law_command(law, s, v + h, r) - hidden_law_command(law, s, v - h, r)) / (2 * h);
      const double dadr = (hidden_law_command(law, s, v, r + h) - hidden_law_command(law, s, v, r - h)) / (2 * h);
      ASSERT_GE(dads, -1e-8) << "s=" << s << " v=" << v << " r=" << r;
      ASSERT_LE(dadv, 1e-8) << "s=" << s << " v=" << v << " r=" << r;
      ASSERT_GE(dadr, -1e-8) << "s=" << s << " v=" << v << " r=" << r;
      const double a = hidden_law_command(law, s, v, r);
      ASSERT_LT(a, law.a_max);  // saturated: the clip never exceeds its limits
      ASSERT_GT(a, -law.b_max);
    }
    // Not vacuous: in normal following the law responds clearly to all three inputs.
    const double v = 20.0, s = law.eta + law.tau * v, r = 0.0;
    const double dads = (hidden_law_command(law, s + h, v, r) - hidden_law_command(law, s - h, v, r)) / (2 * h);
    const double dadv = (hidden_law_command(law, s, v + h, r) - hidden_law_command(law, s, v - h, r)) / (2 * h);
    const double dadr = (hidden_law_command(law, s, v, r + h) - hidden_law_command(law, s, v, r - h)) / (2 * h);
    EXPECT_NEAR(dads, law.k1, 0.01 * law.k1);
    EXPECT_NEAR(dadv, -law.k1 * law.tau, 0.01 * law.k1 * law.tau);  // r held fixed
    EXPECT_NEAR(dadr, law.k2, 0.01 * law.k2);
  }
}

TEST(Synth, GapSettingsGiveTheirDesignedTimeGaps) {
  const TrackSummary lo = summarize_track(generate_synth(options_for(0, GapSetting::kMin)).trajectory);
  const TrackSummary hi = summarize_track(generate_synth(options_for(0, GapSetting::kMax)).trajectory);
  EXPECT_GT(lo.median_time_gap_s, 1.0);
  EXPECT_LT(lo.median_time_gap_s, 1.3);
  EXPECT_GT(hi.median_time_gap_s, 2.0);
  EXPECT_LT(hi.median_time_gap_s, 2.5);
  EXPECT_GT(hi.spacing_mean_m, 1.7 * lo.spacing_mean_m);
  // The max-gap law is the softer one: its follower accelerates less.
  EXPECT_LT(hi.accel_sd_mps2, lo.accel_sd_mps2);
  EXPECT_EQ(lo.rows, 12000u);
  EXPECT_DOUBLE_EQ(lo.duration_s, 1199.9);
}

TEST(Synth, NoiseHasTheConfiguredSizeAndCorrelation) {
  const SynthOptions o = options_for(5, GapSetting::kMin);
  const SynthResult r = generate_synth(o);
  const auto n_vl = difference(r.trajectory.vl, r.clean.vl);
  const auto n_v = difference(r.trajectory.v, r.clean.v);
  const auto n_s = difference(r.trajectory.s, r.clean.s);
  // With 1 s correlation 12000 rows hold ~600 independent values: the sd is known to ~3%.
  EXPECT_NEAR(sd(n_vl), o.noise_speed_mps, 0.12 * o.noise_speed_mps);
  EXPECT_NEAR(sd(n_v), o.noise_speed_mps, 0.12 * o.noise_speed_mps);
  EXPECT_NEAR(sd(n_s), o.noise_spacing_m, 0.12 * o.noise_spacing_m);
  const double rho = std::exp(-0.1 / o.noise_corr_s);
  EXPECT_NEAR(lag1_autocorrelation(n_v), rho, 0.02);
  EXPECT_NEAR(lag1_autocorrelation(n_s), rho, 0.02);
  EXPECT_TRUE(same_bits(r.trajectory.t, r.clean.t));  // time is not measured, it is not noisy

  SynthOptions white = o;
  white.noise_corr_s = 0.0;
  white.noise_speed_mps = 0.2;
  const SynthResult w = generate_synth(white);
  const auto w_v = difference(w.trajectory.v, w.clean.v);
  EXPECT_NEAR(sd(w_v), 0.2, 0.01);  // 12000 independent values: ~0.65% standard error
  EXPECT_NEAR(lag1_autocorrelation(w_v), 0.0, 0.04);
  EXPECT_NEAR(mean(w_v), 0.0, 0.01);

  SynthOptions quiet = o;
  quiet.noise = false;
  const SynthResult q = generate_synth(quiet);
  EXPECT_TRUE(same_bits(q.trajectory, q.clean));
  EXPECT_TRUE(same_bits(q.clean, r.clean));  // the truth does not depend on the noise options
}

TEST(Synth, FollowerNeverReachesTheLead) {
  for (std::uint64_t seed = 0; seed <= 20; ++seed) {
    for (GapSetting setting : {GapSetting::kMin, GapSetting::kMax}) {
      const SynthResult r = generate_synth(options_for(seed, setting));
      const double min_gap = *std::min_element(r.trajectory.s.begin(), r.trajectory.s.end());
      // Crawling behind the low-speed steps the gap closes towards the law's 3.5 m standstill gap.
      EXPECT_GT(min_gap, 2.5) << "seed " << seed << " setting " << to_string(setting);
      double min_time_gap = 1e9;
      for (std::size_t k = 0; k < r.clean.size(); ++k) min_time_gap = std::min(min_time_gap, r.clean.s[k] / r.clean.v[k]);
      // Not only no crash: an ACC keeps a real time gap even through the hardest dip.
      EXPECT_GT(min_time_gap, setting == GapSetting::kMin ? 0.5 : 1.5) << "seed " << seed;
    }
  }
}

TEST(Synth, AllFourProtocolsRecurWithTheirSpeedRanges) {
  const SynthResult r = generate_synth(options_for(11, GapSetting::kMin));
  const Trajectory& tr = r.clean;
  std::map<LeadProtocol, int> count;
  double expected_begin = 0.0;
  for (const LeadBlock& b : r.blocks) {
    ++count[b.protocol];
    EXPECT_DOUBLE_EQ(b.t_begin_s, expected_begin);  // blocks tile the run without gaps
    expected_begin = b.t_end_s;
    // The lead speed inside the block, after 15 s to settle from the previous block (dips: 3 s,
    // as the first dip may start 4 s into the block).
    const double settle = b.protocol == LeadProtocol::kDips ? 3.0 : 15.0;
    std::vector<double> vl, al;
    for (std::size_t k = 0; k + 1 < tr.size(); ++k) {
      if (tr.t[k] >= b.t_begin_s + settle && tr.t[k + 1] < b.t_end_s) {
        vl.push_back(tr.vl[k]);
        al.push_back((tr.vl[k + 1] - tr.vl[k]) / tr.dt);
      }
    }
    if (vl.size() < 100) continue;  // a block cut short by the end of the run
    const double lo = *std::min_element(vl.begin(), vl.end());
    const double hi = *std::max_element(vl.begin(), vl.end());
    const double a_min = *std::min_element(al.begin(), al.end());
    const std::string what = to_string(b.protocol) + " block at " + std::to_string(b.t_begin_s);
    switch (b.protocol) {
      case LeadProtocol::kOscillatory:
        EXPECT_GT(mean(vl), 19.5) << what;
        EXPECT_LT(mean(vl), 23.5) << what;
        EXPECT_GT(hi - lo, 3.0) << what;  // it really oscillates
        EXPECT_GT(lo, 16.5) << what;
        EXPECT_LT(hi, 26.5) << what;
        break;
      case LeadProtocol::kLowSpeedSteps:  // levels drawn in [2, 16] m/s
        EXPECT_GT(lo, 1.5) << what;
        EXPECT_LT(hi, 17.0) << what;
        EXPECT_GT(hi - lo, 2.0) << what;
        break;
      case LeadProtocol::kHighSpeedSteps:
        EXPECT_GT(lo, 21.0) << what;
        EXPECT_LT(hi, 33.0) << what;
        EXPECT_GT(hi - lo, 2.0) << what;
        break;
      case LeadProtocol::kDips:
        ASSERT_GE(b.params["dips"].size(), 1u) << what;
        EXPECT_LT(lo, b.params["cruise_speed_mps"].get<double>() - 5.5) << what;  // dips are >= 6 m/s deep
        EXPECT_LT(a_min, -1.8) << what;    // braking harder than in any other protocol
        EXPECT_GT(a_min, -4.1) << what;    // but within the lead's limit
        break;
    }
  }
  EXPECT_DOUBLE_EQ(expected_begin, 1200.0);
  for (LeadProtocol p : {LeadProtocol::kOscillatory, LeadProtocol::kLowSpeedSteps, LeadProtocol::kHighSpeedSteps,
                         LeadProtocol::kDips}) {
    EXPECT_GE(count[p], 4) << to_string(p);  // every protocol recurs through a 1200 s run
  }
  EXPECT_EQ(r.meta["lead"]["blocks"].size(), r.blocks.size());
}

TEST(Synth, LeadMotionIsSmooth) {
  const Trajectory tr = generate_synth(options_for(2, GapSetting::kMin)).clean;
  double max_jerk = 0.0, a_lo = 0.0, a_hi = 0.0;
  for (std::size_t k = 0; k + 2 < tr.size(); ++k) {
    const double a0 = (tr.vl[k + 1] - tr.vl[k]) / tr.dt, a1 = (tr.vl[k + 2] - tr.vl[k + 1]) / tr.dt;
    max_jerk = std::max(max_jerk, std::abs(a1 - a0) / tr.dt);
    a_lo = std::min(a_lo, a0);
    a_hi = std::max(a_hi, a0);
  }
  EXPECT_LT(max_jerk, 8.5);  // the dips' jerk limit (8 m/s^3) is the largest
  EXPECT_GT(a_lo, -4.05);
  EXPECT_LT(a_hi, 2.05);
}

TEST(Synth, OvrvModeObeysTheLawExactly) {
  SynthOptions o = options_for(4, GapSetting::kMin, 600.0);
  o.noise = false;
  const OvrvParams p{0.08, 0.35, 6.0, 1.4};
  o.ovrv_law = p;
  const SynthResult r = generate_synth(o);
  const Trajectory& tr = r.trajectory;
  ASSERT_EQ(tr.size(), 6000u);
  EXPECT_DOUBLE_EQ(tr.s[0], p.eta + p.tau * tr.v[0]);  // starts at equilibrium
  EXPECT_DOUBLE_EQ(tr.v[0], tr.vl[0]);
  for (std::size_t k = 0; k + 1 < tr.size(); ++k) {
    const double a = ovrv_acceleration(p.k1, p.k2, p.eta, p.tau, tr.s[k], tr.v[k], tr.vl[k] - tr.v[k]);
    ASSERT_NEAR((tr.v[k + 1] - tr.v[k]) / tr.dt, a, 1e-9) << "row " << k;
    ASSERT_NEAR((tr.s[k + 1] - tr.s[k]) / tr.dt, tr.vl[k] - tr.v[k], 1e-9) << "row " << k;  // paper Euler
  }
  // Same seed, same lead as the hidden-law run.
  EXPECT_TRUE(same_bits(tr.vl, generate_synth(options_for(4, GapSetting::kMin, 600.0)).clean.vl));
  EXPECT_EQ(r.meta["follower"]["law"], "ovrv");
  EXPECT_DOUBLE_EQ(r.meta["follower"]["params"]["tau"].get<double>(), p.tau);
}

TEST(Synth, BadOptionsAreInputErrors) {
  SynthOptions o;
  o.duration_s = 0.5;
  EXPECT_THROW(generate_synth(o), InputError);
  o.duration_s = std::nan("");
  EXPECT_THROW(generate_synth(o), InputError);
  o = SynthOptions{};
  o.noise_corr_s = -1.0;
  EXPECT_THROW(generate_synth(o), InputError);
  o = SynthOptions{};
  o.noise_speed_mps = std::numeric_limits<double>::infinity();
  EXPECT_THROW(generate_synth(o), InputError);
  // An undamped OVRV law (k2 = 0) oscillates ever wider under Euler steps until it reaches the
  // lead: refused, with the field named.
  o = SynthOptions{};
  o.ovrv_law = OvrvParams{0.5, 0.0, 2.0, 0.1};
  try {
    generate_synth(o);
    ADD_FAILURE() << "expected an InputError";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "ovrv_law");
  }
  EXPECT_EQ(parse_gap_setting("max"), GapSetting::kMax);
  EXPECT_THROW(parse_gap_setting("medium"), InputError);
}

TEST(Synth, SummaryStatisticsAreComputedAsDocumented) {
  Trajectory tr;
  tr.dt = 0.1;
  tr.t = {0.0, 0.1, 0.2, 0.3};
  tr.vl = {10.0, 10.0, 10.0, 10.0};
  tr.v = {10.0, 10.2, 10.2, 10.0};  // accelerations 2, 0, -2: mean 0, sample sd 2
  tr.s = {20.0, 22.0, 30.0, 10.0};
  const TrackSummary t = summarize_track(tr);
  EXPECT_EQ(t.rows, 4u);
  EXPECT_NEAR(t.duration_s, 0.3, 1e-12);
  EXPECT_DOUBLE_EQ(t.spacing_mean_m, 20.5);
  EXPECT_DOUBLE_EQ(t.spacing_min_m, 10.0);
  EXPECT_DOUBLE_EQ(t.spacing_max_m, 30.0);
  EXPECT_DOUBLE_EQ(t.speed_mean_mps, 10.1);
  EXPECT_NEAR(t.accel_sd_mps2, 2.0, 1e-9);
  // time gaps 2.0, 2.157, 2.941, 1.0: median of an even count is the mean of the middle two
  EXPECT_NEAR(t.median_time_gap_s, 0.5 * (2.0 + 22.0 / 10.2), 1e-12);
}

TEST(SynthCsv, WriterUsesTheReadersHeaderAndSixDecimals) {
  Trajectory tr;
  tr.source = "unit";
  tr.t = {0.0, 0.1};
  tr.vl = {12.3456789, 1e-7};
  tr.v = {-0.0000001, 3.0};
  tr.s = {1.0 / 3.0, 250.0};
  EXPECT_EQ(format_pair_csv(tr),
            "time_s,lead_speed_mps,follower_speed_mps,spacing_m\n"
            "0,12.345679,0,0.333333\n"
            "0.1,0,3,250\n");
  tr.s[1] = std::nan("");
  try {
    format_pair_csv(tr);
    ADD_FAILURE() << "expected an InputError";
  } catch (const InputError& e) {
    EXPECT_EQ(e.line(), 3u);
    EXPECT_EQ(e.field(), "spacing_m");
  }
  tr.s.pop_back();
  EXPECT_THROW(format_pair_csv(tr), InputError);
}

TEST(SynthCsv, RoundTripThroughTheReader) {
  const SynthResult r = generate_synth(options_for(9, GapSetting::kMax, 300.0));
  const std::string text = format_pair_csv(r.trajectory);
  const Trajectory back = parse_trajectory_text(text, "synth_max_gap.csv");
  ASSERT_EQ(back.size(), r.trajectory.size());
  EXPECT_NEAR(back.dt, 0.1, 1e-12);
  double worst = 0.0;
  for (std::size_t k = 0; k < back.size(); ++k) {
    worst = std::max({worst, std::abs(back.t[k] - r.trajectory.t[k]), std::abs(back.vl[k] - r.trajectory.vl[k]),
                      std::abs(back.v[k] - r.trajectory.v[k]), std::abs(back.s[k] - r.trajectory.s[k])});
  }
  EXPECT_LE(worst, 5.0000001e-7);
  // Times are written exactly (k / 10 prints as k/10).
  EXPECT_EQ(back.t[1234], 123.4);
}

}  // namespace
}  // namespace racer
