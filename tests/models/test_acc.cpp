// The ACC law (models/acc.h): its modes, its equilibrium, its rationality everywhere (central
// differences over random states, across the kinks), and its model file's validation.
#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <span>
#include <vector>

#include <gtest/gtest.h>

#include "common/error.h"
#include "eval/integrator.h"
#include "models/acc.h"
#include "runtime/model_file.h"

namespace racer {
namespace {

AccParams params() {
  AccParams p;
  p.T = 1.3;
  p.s0 = 3.5;
  p.k_s = 0.12;
  p.k_v = 0.35;
  p.k_ca_s = 0.4;
  p.k_ca_v = 0.25;
  p.v_set = 30.0;
  p.a_max = 2.0;
  p.b_max = 6.0;
  return p;
}

TEST(AccLaw, ModesAreTheDocumentedFormulas) {
  const AccParams p = params();
  // Gap control with a positive gap error and an opening gap: the plain gains.
  double s = 40, v = 15, r = 0.5;
  double e = s - p.s0 - p.T * v;
  EXPECT_DOUBLE_EQ(acc_gap_law(p, s, v, r), p.k_s * e + p.k_v * r);
  // Too close and closing in: the collision-avoidance gains add.
  s = 10, v = 15, r = -1.0;
  e = s - p.s0 - p.T * v;
  EXPECT_DOUBLE_EQ(acc_gap_law(p, s, v, r), (p.k_s + p.k_ca_s) * e + (p.k_v + p.k_ca_v) * r);
  // Far behind a fast leader: the set speed binds (the smaller of the two).
  EXPECT_DOUBLE_EQ(acc_acceleration(p, 120, 29.5, 3.0), p.k_set * (p.v_set - 29.5));
  // The closing brake: closing in fast on a gap that is still long for the gap law; it brakes at
  // least the kinematic need n wherever n exceeds a_max, and caps nothing while opening.
  // (Weak relative-speed gains, as several OpenACC fits have: the gap law alone would not.)
  AccParams weak = p;
  weak.k_v = 0.05;
  weak.k_ca_v = 0.1;
  s = 60, v = 25, r = -16.0;
  const double n = r * r / (2 * (s - weak.s0));
  ASSERT_GT(n, weak.a_max);
  EXPECT_DOUBLE_EQ(acc_closing_brake(weak.s0, weak.a_max, s, r), weak.a_max - 2 * n);
  EXPECT_LE(acc_acceleration(weak, s, v, r), -n);
  EXPECT_GT(acc_gap_law(weak, s, v, r), -n) << "the gap law alone would brake less than the kinematics need";
  EXPECT_EQ(acc_closing_brake(p.s0, p.a_max, s, 0.5), p.a_max);  // opening: nothing to avoid
  EXPECT_NEAR(acc_closing_brake(p.s0, p.a_max, s, -1e-9), p.a_max, 1e-12);  // continuous at r = 0
  // The limits.
  EXPECT_DOUBLE_EQ(acc_acceleration(p, 150, 5, 5), p.a_max);
  EXPECT_DOUBLE_EQ(acc_acceleration(p, 4, 30, -10), -p.b_max);
}

// The set speed is the driver's: a state that carries one (SUMO's road, --set-speed road) is
// driven to it, one without (NaN, the data offline) to the calibrated v_set.
TEST(AccLaw, ASetSpeedInTheStateReplacesTheCalibratedOne) {
  AccParams p;
  p.v_set = 15.0;
  const AccModel model(p);
  CfState far{150.0, 20.0, 30.0};  // an open gap: the speed law decides
  EXPECT_DOUBLE_EQ(model.acceleration(std::span<const CfState>(&far, 1)), std::max(-p.b_max, p.k_set * (15.0 - 20.0)));
  far.set_speed = 30.0;
  EXPECT_DOUBLE_EQ(model.acceleration(std::span<const CfState>(&far, 1)), std::min(p.a_max, p.k_set * (30.0 - 20.0)));
  // Nothing but the speed law moves: a short gap brakes the same whatever the setting.
  CfState close{8.0, 20.0, 18.0};
  const double a_model = model.acceleration(std::span<const CfState>(&close, 1));
  close.set_speed = 40.0;
  EXPECT_DOUBLE_EQ(model.acceleration(std::span<const CfState>(&close, 1)), a_model);
  // A nonsense setting (0, negative) is no setting; +inf is a set speed that never binds.
  for (double bad : {0.0, -5.0}) {
    far.set_speed = bad;
    EXPECT_DOUBLE_EQ(model.acceleration(std::span<const CfState>(&far, 1)), std::max(-p.b_max, p.k_set * (15.0 - 20.0)));
  }
  far.set_speed = std::numeric_limits<double>::infinity();
  EXPECT_DOUBLE_EQ(model.acceleration(std::span<const CfState>(&far, 1)), p.a_max);
}

TEST(AccLaw, EquilibriumIsTheConstantTimeGap) {
  const AccParams p = params();
  for (double v : {0.0, 5.0, 15.0, 25.0}) {
    EXPECT_NEAR(acc_acceleration(p, acc_equilibrium_gap(p, v), v, 0.0), 0.0, 1e-12) << v;
  }
  // A constant time gap: the gap grows with the speed (OVRV's usual OpenACC fit, tau = 0, does not).
  EXPECT_GT(acc_equilibrium_gap(p, 30) - acc_equilibrium_gap(p, 10), 20 * p.T - 1e-12);
}

TEST(AccLaw, RationalEverywhereIncludingAcrossItsKinks) {
  // Central differences at random states, many of them across a mode boundary (e = 0, r = 0, the
  // set speed, the limits): a piecewise-linear law with the right slope signs never violates.
  const AccParams p = params();
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> S(0.5, 150), V(0, 45), R(-15, 15);
  const double h = 1e-4;
  for (int i = 0; i < 20000; ++i) {
    const double s = S(rng), v = V(rng), r = R(rng);
    const double dv = (acc_acceleration(p, s, v + h, r) - acc_acceleration(p, s, v - h, r)) / (2 * h);
    const double ds = (acc_acceleration(p, s + h, v, r) - acc_acceleration(p, s - h, v, r)) / (2 * h);
    const double dr = (acc_acceleration(p, s, v, r + h) - acc_acceleration(p, s, v, r - h)) / (2 * h);
    ASSERT_LE(dv, 1e-9) << s << " " << v << " " << r;
    ASSERT_GE(ds, -1e-9) << s << " " << v << " " << r;
    ASSERT_GE(dr, -1e-9) << s << " " << v << " " << r;
  }
}

// The safe speed: it acts only where the car could not stop behind a leader braking as hard as it
// can itself, which at equal speeds is a time gap shorter than the reaction time.
TEST(AccLaw, SafeSpeedBindsOnlyBelowTheReactionTimeGap) {
  const AccParams p = params();
  for (double v : {5.0, 15.0, 30.0}) {
    // At equal speeds v_safe = v exactly at s - s0 = v t_r.
    EXPECT_NEAR(acc_safe_speed_law(p.s0, p.b_max, p.s0 + v * kSafeReactionTime, v, 0.0), 0.0, 1e-9) << v;
    EXPECT_GT(acc_safe_speed_law(p.s0, p.b_max, p.s0 + 1.1 * v * kSafeReactionTime, v, 0.0), 0.0) << v;
    EXPECT_LT(acc_safe_speed_law(p.s0, p.b_max, p.s0 + 0.9 * v * kSafeReactionTime, v, 0.0), 0.0) << v;
    // At the law's own equilibrium (T > t_r) it leaves the gap law alone.
    EXPECT_GT(acc_safe_speed_law(p.s0, p.b_max, acc_equilibrium_gap(p, v), v, 0.0), 1.0) << v;
  }
  // Closing in fast on a leader that is slower: from 30 m/s at 20 m behind a car at 10 m/s it asks
  // for more than the closing brake and the gap law (which assume the leader keeps its speed).
  AccParams weak = p;
  weak.k_v = 0.05;
  weak.k_ca_v = 0.1;
  const double s = 25, v = 30, r = -20;
  const double safe = acc_safe_speed_law(weak.s0, weak.b_max, s, v, r);
  EXPECT_LT(safe, acc_closing_brake(weak.s0, weak.a_max, s, r));
  EXPECT_DOUBLE_EQ(acc_acceleration(weak, s, v, r), std::max(-weak.b_max, safe));
}

// Ten copies of a string-unstable law (AstaZero car 5's calibration, lambda_2 < 0) behind a lead
// that brakes hard from motorway speed again and again: the copies amplify each braking into
// harder ones down the platoon, until each car has to out-brake the one ahead. The safe speed keeps
// every gap open; without it SUMO's 10-car platoons of this car collided (docs/results.md).
TEST(AccLaw, TenCopiesOfAStringUnstableCarNeverCollideBehindAHardBrakingLead) {
  AccParams p;
  p.T = 0.95;
  p.s0 = 2.2;
  p.k_s = 0.066;
  p.k_v = 0.25;
  p.k_ca_s = 0.17;
  p.k_ca_v = 0.1;
  p.v_set = 34.3;
  p.a_max = 1.58;
  p.b_max = 6.0;
  ASSERT_LT(p.k_s * p.T * p.T + 2 * p.k_v * p.T - 2, 0.0) << "string unstable";
  const double dt = 0.1, top = 33.0;
  const int n = 10;
  std::vector<double> s(n, acc_equilibrium_gap(p, top)), v(n, top), a(n);
  double lead = top, min_gap = std::numeric_limits<double>::infinity(), hardest = 0;
  for (int k = 0; k < 6000; ++k) {  // 600 s: ten brakings
    const double phase = std::fmod(k * dt, 60.0);
    const double a_lead = phase < 10 ? 0.0 : phase < 30 ? (lead > 10.0 ? -4.0 : 0.0) : (lead < top ? 1.5 : 0.0);
    for (int i = 0; i < n; ++i) a[i] = acc_acceleration(p, s[i], v[i], (i == 0 ? lead : v[i - 1]) - v[i]);
    for (int i = n - 1; i >= 0; --i) {  // each with its leader's speed before the step (the paper's Euler)
      const double vl = i == 0 ? lead : v[i - 1];
      integrate_step(Integrator::kPaperEuler, dt, a[i], vl, vl, s[i], v[i]);
      min_gap = std::min(min_gap, s[i]);
      hardest = std::min(hardest, a[i]);
    }
    lead = std::clamp(lead + a_lead * dt, 0.0, top);
  }
  EXPECT_LT(hardest, -4.0) << "the platoon amplified the lead's braking";
  EXPECT_GT(min_gap, 0.5 * p.s0);
}

TEST(AccLaw, GapLawSlopesAreBoundedBelowEverywhere) {
  // What the blend's ramps rest on (runtime/support_blend.h): the gap law's slopes never fall
  // below (T k_s, k_s, k_v) in magnitude.
  const AccParams p = params();
  const auto m = acc_gap_law_min_slopes(p);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> S(0.5, 150), V(0, 45), R(-15, 15);
  const double h = 1e-5;
  for (int i = 0; i < 5000; ++i) {
    const double s = S(rng), v = V(rng), r = R(rng);
    EXPECT_LE((acc_gap_law(p, s, v + h, r) - acc_gap_law(p, s, v - h, r)) / (2 * h), -m[0] * (1 - 1e-6));
    EXPECT_GE((acc_gap_law(p, s + h, v, r) - acc_gap_law(p, s - h, v, r)) / (2 * h), m[1] * (1 - 1e-6));
    EXPECT_GE((acc_gap_law(p, s, v, r + h) - acc_gap_law(p, s, v, r - h)) / (2 * h), m[2] * (1 - 1e-6));
  }
}

nlohmann::json acc_doc(const AccParams& p) {
  return {{"format", "racer-model"}, {"version", 1}, {"kind", "acc"}, {"params", acc_params_to_json(p)}};
}

TEST(AccLaw, ModelFileRoundTripsAndIsDefinedEverywhere) {
  const LoadedModel m = model_from_json(acc_doc(params()), "acc.json");
  EXPECT_EQ(m.model->kind(), "acc");
  EXPECT_TRUE(m.model->defined_everywhere());
  EXPECT_FALSE(m.model->learned());
  const CfState x{20, 12, 11};
  EXPECT_DOUBLE_EQ(m.model->acceleration(std::span<const CfState>(&x, 1)), acc_acceleration(params(), 20, 12, -1));
}

TEST(AccLaw, FileWithoutATimeGapOrWithANegativeGainIsRefusedNamingTheField) {
  auto error = [](const AccParams& p) -> std::string {
    try {
      model_from_json(acc_doc(p), "acc.json");
    } catch (const InputError& e) {
      return e.what();
    }
    return "(no error)";
  };
  AccParams p = params();
  p.T = 0;  // OVRV's tau = 0: no time-gap policy
  EXPECT_NE(error(p).find("params.T"), std::string::npos) << error(p);
  p = params();
  p.k_ca_v = -0.1;
  EXPECT_NE(error(p).find("params.k_ca_v"), std::string::npos) << error(p);
  p = params();
  p.k_s = 0;
  EXPECT_NE(error(p).find("params.k_s"), std::string::npos) << error(p);
}

}  // namespace
}  // namespace racer
