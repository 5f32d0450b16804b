// racer-m, the monotone-by-construction network (models/net_monotone.h): the projection and the
// initial signing land on the sign pattern, a network on the pattern is monotone in the current
// state for any history (checked with finite, not just infinitesimal, changes of the state), a
// network off the pattern is not, and a file cannot claim a guarantee its weights do not have.
#include <cmath>
#include <fstream>
#include <string>

#include <gtest/gtest.h>

#include "common/error.h"
#include "models/net_monotone.h"
#include "models/ovrv.h"
#include "models/physics_head.h"
#include "runtime/model_file.h"
#include "runtime/net_model.h"
#include "runtime/net_test_util.h"

namespace racer {
namespace {

using nlohmann::json;
using test::random_states;
using test::random_weights;
using test::small_spec;

NetSpec monotone_spec() {
  NetSpec spec = small_spec(2, 8, 5, 6, 5, /*sees_current=*/false);
  spec.monotone = true;
  return spec;
}

TEST(NetMonotone, ProjectionLandsOnThePatternAndLeavesFreeWeightsAlone) {
  const NetSpec spec = monotone_spec();
  const NetWeights raw = random_weights(spec, 3);
  ASSERT_TRUE(monotone_violation(raw).has_value());  // a random net is off the pattern
  NetWeights w = raw;
  project_monotone(w);
  EXPECT_FALSE(monotone_violation(w).has_value());
  EXPECT_TRUE(w.lstm[0].W_hh.isApprox(raw.lstm[0].W_hh));
  EXPECT_TRUE(w.seq_W.isApprox(raw.seq_W));
  EXPECT_TRUE(w.merge_W.leftCols(spec.dense).isApprox(raw.merge_W.leftCols(spec.dense)));
  EXPECT_TRUE((w.phy_W.col(0).array() <= 0).all());
  EXPECT_TRUE((w.phy_W.rightCols(2).array() >= 0).all());
  EXPECT_TRUE((w.merge_W.rightCols(spec.dense).array() >= 0).all());
  EXPECT_TRUE((w.out_W.array() >= 0).all());
  // Clamping: an entry already on the right side is unchanged, one on the wrong side becomes 0.
  EXPECT_EQ(w.out_W(0, 0), std::max(raw.out_W(0, 0), 0.0));
}

TEST(NetMonotone, InitialSigningKeepsMagnitudes) {
  const NetSpec spec = monotone_spec();
  const NetWeights raw = random_weights(spec, 4);
  NetWeights w = raw;
  sign_initial_weights(w);
  EXPECT_FALSE(monotone_violation(w).has_value());
  EXPECT_TRUE(w.phy_W.cwiseAbs().isApprox(raw.phy_W.cwiseAbs()));
  EXPECT_TRUE(w.out_W.cwiseAbs().isApprox(raw.out_W.cwiseAbs()));
}

// a(window with the current row changed) compared with a(window), for steps from tiny to huge;
// persistent: every row of the window changed alike (the same state change, held all along).
struct Probe {
  int wrong_sign = 0, checked = 0;
};
Probe probe(const NetModel& model, unsigned seed, bool persistent = false) {
  Probe p;
  const auto L = static_cast<std::size_t>(model.history_length());
  const std::vector<CfState> states = random_states(L * 200, seed);
  for (std::size_t w = 0; w < 200; ++w) {
    std::vector<CfState> win(states.begin() + static_cast<std::ptrdiff_t>(w * L),
                             states.begin() + static_cast<std::ptrdiff_t>((w + 1) * L));
    const double a0 = model.acceleration(win);
    for (const double step : {1e-3, 0.5, 5.0, 40.0}) {
      // +s: a must not decrease. +v at fixed r (vl moves with v): must not increase. +r (vl alone): must not decrease.
      for (int dir = 0; dir < 3; ++dir) {
        std::vector<CfState> moved = win;
        for (std::size_t k = persistent ? 0 : L - 1; k < L; ++k) {
          CfState& cur = moved[k];
          if (dir == 0) cur.s += step;
          if (dir == 1) {
            cur.v += step;
            cur.vl += step;
          }
          if (dir == 2) cur.vl += step;
        }
        const double change = model.acceleration(moved) - a0;
        const bool wrong = dir == 1 ? change > 0 : change < 0;
        p.wrong_sign += wrong ? 1 : 0;
        ++p.checked;
      }
    }
  }
  return p;
}

TEST(NetMonotone, OnThePatternTheAccelerationIsMonotoneInTheCurrentStateForAnyHistory) {
  const NetSpec spec = monotone_spec();
  for (const double scale : {1.0, 3.0}) {  // 3: saturated gates and activations
    for (unsigned seed = 10; seed < 14; ++seed) {
      NetWeights w = random_weights(spec, seed, scale);
      project_monotone(w);
      const NetModel model("racer-m", spec, w, NetPrecision::kDouble);
      const Probe p = probe(model, seed + 100);
      EXPECT_EQ(p.wrong_sign, 0) << "seed " << seed << " scale " << scale << ": " << p.wrong_sign << " of "
                                 << p.checked << " state changes moved a the wrong way";
    }
  }
}

TEST(NetMonotone, OffThePatternTheSameProbeFindsWrongSigns) {
  // The control for the test above: without the projection the probe does see violations.
  NetSpec spec = monotone_spec();
  spec.monotone = false;
  int wrong = 0;
  for (unsigned seed = 10; seed < 14; ++seed) {
    const NetModel model("racer-past", spec, random_weights(spec, seed, 3.0), NetPrecision::kDouble);
    wrong += probe(model, seed + 100).wrong_sign;
  }
  EXPECT_GT(wrong, 0);
}

// racer-mi: the same sign pattern with an LSTM that reads the changes between rows.
NetSpec increments_monotone_spec() {
  NetSpec spec = test::increments_spec(2, 8, 5, 6, 5);
  spec.monotone = true;
  return spec;
}

TEST(NetMonotone, ChangeReadingNetIsMonotoneInEveryPersistentChangeOfState) {
  const NetSpec spec = increments_monotone_spec();
  int current_row_wrong = 0;
  for (const double scale : {1.0, 3.0}) {
    for (unsigned seed = 30; seed < 34; ++seed) {
      NetWeights w = random_weights(spec, seed, scale);
      project_monotone(w);
      const NetModel model("racer-mi", spec, w, NetPrecision::kDouble);
      const Probe p = probe(model, seed + 200, /*persistent=*/true);
      EXPECT_EQ(p.wrong_sign, 0) << "seed " << seed << " scale " << scale << ": " << p.wrong_sign << " of "
                                 << p.checked << " persistent state changes moved a the wrong way";
      current_row_wrong += probe(model, seed + 200).wrong_sign;
    }
  }
  // What racer-mi does not promise: the current row alone moves the last change (the latest
  // acceleration), and that may move a either way.
  EXPECT_GT(current_row_wrong, 0);
}

std::string load_error(const json& doc, const std::string& name) {
  try {
    (void)model_from_json(doc, name);
  } catch (const InputError& e) {
    return e.what();
  }
  return "(loaded without error)";
}

TEST(NetMonotone, FilesMustKeepTheirPromise) {
  const NetSpec spec = monotone_spec();
  NetWeights w = random_weights(spec, 21);
  project_monotone(w);
  const json good = model_to_json(NetModel("racer-m", spec, w), json::object());
  EXPECT_EQ(good["params"]["spec"]["monotone"], true);
  const LoadedModel loaded = model_from_json(good, "m.json");
  EXPECT_EQ(loaded.model->kind(), "racer-m");

  json doc = good;
  doc["params"]["weights"]["out_W"]["data"][2] = -0.25;  // breaks a >= 0 entry
  std::string e = load_error(doc, "flipped.json");
  EXPECT_NE(e.find("flipped.json"), std::string::npos) << e;
  EXPECT_NE(e.find("out_W"), std::string::npos) << e;
  EXPECT_NE(e.find("monotone"), std::string::npos) << e;

  doc = good;
  doc["params"]["weights"]["phy_W"]["data"][0] = 0.5;  // row 0, column v: must be <= 0
  e = load_error(doc, "v.json");
  EXPECT_NE(e.find("phy_W"), std::string::npos) << e;
  EXPECT_NE(e.find("<= 0"), std::string::npos) << e;

  doc = good;
  doc["params"]["spec"]["monotone"] = false;  // racer-m without the guarantee
  EXPECT_NE(load_error(doc, "a.json").find("spec.monotone"), std::string::npos);

  doc = good;
  doc["kind"] = "racer-past";  // only racer-m may be monotone
  EXPECT_NE(load_error(doc, "b.json").find("spec.monotone"), std::string::npos);

  doc = good;
  doc["params"]["spec"]["seq_sees_current"] = true;
  doc["params"]["spec"].erase("history_length");
  EXPECT_NE(load_error(doc, "c.json").find("seq_sees_current"), std::string::npos);

  doc = good;
  doc["params"]["spec"]["monotone"] = "yes";
  EXPECT_NE(load_error(doc, "d.json").find("must be true or false"), std::string::npos);

  // racer-mi: its promise needs both the pattern and the change-reading LSTM.
  {
    const NetSpec ispec = increments_monotone_spec();
    NetWeights iw = random_weights(ispec, 22);
    project_monotone(iw);
    const json mi = model_to_json(NetModel("racer-mi", ispec, iw), json::object());
    EXPECT_EQ(mi["params"]["spec"]["seq_input"], "increments");
    EXPECT_EQ(model_from_json(mi, "mi.json").model->kind(), "racer-mi");
    doc = mi;
    doc["params"]["spec"]["seq_input"] = "levels";
    doc["params"]["spec"].erase("history_length");
    e = load_error(doc, "levels.json");
    EXPECT_NE(e.find("spec.seq_input"), std::string::npos) << e;
    doc = mi;
    doc["kind"] = "racer";
    doc["params"]["spec"]["monotone"] = false;
    e = load_error(doc, "racer.json");
    EXPECT_NE(e.find("only kinds 'racer-mi' and 'racer-phys'"), std::string::npos) << e;
    doc = mi;
    doc["params"]["spec"].erase("seq_input");  // a racer-mi file without its input kind
    e = load_error(doc, "noinput.json");
    EXPECT_NE(e.find("seq_input"), std::string::npos) << e;
    doc = mi;
    doc["params"]["spec"]["seq_input"] = "deltas";
    e = load_error(doc, "deltas.json");
    EXPECT_NE(e.find("seq_input"), std::string::npos) << e;
    EXPECT_NE(e.find("\"levels\" or \"increments\""), std::string::npos) << e;
    doc = mi;
    doc["params"]["spec"]["normalisation"].erase("increment_std");
    e = load_error(doc, "nostd.json");
    EXPECT_NE(e.find("increment_std"), std::string::npos) << e;
    doc = mi;
    doc["params"]["spec"]["normalisation"]["increment_std"][2] = 0.0;
    e = load_error(doc, "zerostd.json");
    EXPECT_NE(e.find("increment_std[2]"), std::string::npos) << e;
    doc = mi;
    doc["params"]["spec"]["seq_sees_current"] = false;
    doc["params"]["spec"].erase("history_length");
    e = load_error(doc, "past.json");
    EXPECT_NE(e.find("seq_sees_current"), std::string::npos) << e;
  }

  // Files written before the monotone variant existed carry no flag and are not monotone.
  doc = good;
  doc["kind"] = "racer-past";
  doc["params"]["spec"].erase("monotone");
  doc["params"]["spec"].erase("seq_input");  // nor the input kind: they read levels
  EXPECT_EQ(model_from_json(doc, "old.json").model->kind(), "racer-past");
}

// ---- racer-phys: the calibrated OVRV plus racer-m's network as a bounded, fading correction ----

// The network's own output c for a window: the independent scalar reference, without the head.
double correction_input(const NetSpec& phys, const NetWeights& w, const std::vector<CfState>& win) {
  NetSpec plain = phys;
  plain.physics.reset();
  return test::reference_forward(plain, w, win);
}

std::vector<std::vector<CfState>> windows_of(std::size_t L, std::size_t count, unsigned seed) {
  const std::vector<CfState> states = random_states(L * count, seed);
  std::vector<std::vector<CfState>> out;
  for (std::size_t w = 0; w < count; ++w) {
    out.emplace_back(states.begin() + static_cast<std::ptrdiff_t>(w * L),
                     states.begin() + static_cast<std::ptrdiff_t>((w + 1) * L));
  }
  return out;
}

TEST(PhysicsHead, RuntimeIsThePhysicsPlusTheBoundedFadedCorrection) {
  const NetSpec spec = test::physics_spec(2, 8, 5, 6, 5);
  NetWeights w = random_weights(spec, 41, 3.0);
  project_monotone(w);
  const NetModel model("racer-phys", spec, w, NetPrecision::kDouble);
  const PhysicsHead& h = *spec.physics;
  const auto wins = windows_of(static_cast<std::size_t>(model.history_length()), 300, 42);
  std::vector<CfState> all;
  for (const auto& win : wins) all.insert(all.end(), win.begin(), win.end());
  std::vector<double> batch(wins.size());
  model.acceleration_batch(all, batch);
  int faded = 0, inside = 0;
  for (std::size_t i = 0; i < wins.size(); ++i) {
    const CfState& x = wins[i].back();
    const double c = correction_input(spec, w, wins[i]);
    const auto e = envelope_gates(h, x.v, x.s, x.r());
    const double want = h.k1 * (x.s - h.eta - h.tau * x.v) + h.k2 * x.r() + h.bound * e[0] * e[1] * e[2] * std::tanh(c / h.bound);
    EXPECT_NEAR(model.acceleration(wins[i]), want, 1e-12) << i;
    EXPECT_NEAR(batch[i], model.acceleration(wins[i]), 1e-12) << i;
    faded += e[0] * e[1] * e[2] < 1 ? 1 : 0;
    inside += e[0] * e[1] * e[2] == 1 ? 1 : 0;
  }
  EXPECT_GT(faded, 30);   // the test states exercise the fade ...
  EXPECT_GT(inside, 30);  // ... and the inside of the envelope
}

TEST(PhysicsHead, FarFromTheDataItIsTheCalibratedOvrvAndNowhereMoreThanTheBoundAway) {
  const NetSpec spec = test::physics_spec(2, 8, 5, 6, 5);
  const PhysicsHead& h = *spec.physics;
  NetWeights w = random_weights(spec, 43, 3.0);
  project_monotone(w);
  w.out_b(0) = 5.0;  // a network that wants a large correction everywhere
  const NetModel model("racer-phys", spec, w);
  const OvrvModel ovrv(OvrvParams{h.k1, h.k2, h.eta, h.tau});
  double largest = 0;
  for (auto win : windows_of(static_cast<std::size_t>(model.history_length()), 300, 44)) {
    const double gap = model.acceleration(win) - ovrv.acceleration(win);
    EXPECT_LT(std::abs(gap), h.bound);
    largest = std::max(largest, std::abs(gap));
    // Beyond a ramp, whatever the history: the OVRV, bit for bit.
    for (const int out : {0, 1, 2, 3}) {
      CfState& x = win.back();
      if (out == 0) x.s = h.hi[1] + h.ramp[1] + 0.1;           // a large gap
      if (out == 1) x.s = std::max(0.5, h.lo[1] - h.ramp[1] - 0.1);  // a short one
      if (out == 2) x.vl = x.v + h.lo[2] - h.ramp[2] - 0.5;   // closing fast: the leader brakes hard
      if (out == 3) {                                         // motorway speed
        x.v = h.hi[0] + h.ramp[0] + 1;
        x.vl = x.v;
      }
      win.front().v = 1e3;  // an absurd history changes nothing there
      EXPECT_EQ(model.acceleration(win), ovrv.acceleration(win)) << "case " << out;
    }
  }
  EXPECT_GT(largest, 0.5 * h.bound);  // the bound was approached, so the check above had teeth
}

TEST(PhysicsHead, MonotoneForAnyHistoryAndTheFadeLeavesHalfThePhysicsSlope) {
  const NetSpec spec = test::physics_spec(2, 8, 5, 6, 5);
  const PhysicsHead& h = *spec.physics;
  for (const double scale : {1.0, 3.0}) {
    for (unsigned seed = 50; seed < 54; ++seed) {
      NetWeights w = random_weights(spec, seed, scale);
      project_monotone(w);
      const NetModel model("racer-phys", spec, w, NetPrecision::kDouble);
      EXPECT_EQ(probe(model, seed + 300).wrong_sign, 0) << "seed " << seed << " scale " << scale;
      EXPECT_EQ(probe(model, seed + 300, /*persistent=*/true).wrong_sign, 0) << "seed " << seed << " scale " << scale;
      // Secant slopes over small steps: at least (1 - kFadeShare) of the physics' own slope.
      for (const auto& win : windows_of(static_cast<std::size_t>(model.history_length()), 100, seed + 400)) {
        const double step = 1e-4, a0 = model.acceleration(win);
        std::vector<CfState> ms = win, mv = win, mr = win;
        ms.back().s += step;
        mv.back().v += step;
        mv.back().vl += step;
        mr.back().vl += step;
        EXPECT_GE((model.acceleration(ms) - a0) / step, (1 - kFadeShare) * h.k1 - 1e-6);
        EXPECT_LE((model.acceleration(mv) - a0) / step, -(1 - kFadeShare) * h.k1 * h.tau + 1e-6);
        EXPECT_GE((model.acceleration(mr) - a0) / step, (1 - kFadeShare) * h.k2 - 1e-6);
      }
    }
  }
}

TEST(PhysicsHead, AGateSteeperThanThePhysicsSlopesBreaksMonotonicity) {
  // The control for the construction: the same network and physics, with ramps a tenth as wide as
  // the slope budget allows. The gate's slope times the correction then beats the physics' slope.
  const NetSpec spec = test::physics_spec(2, 8, 5, 6, 5);
  PhysicsHead steep = *spec.physics;
  for (double& wdt : steep.ramp) wdt /= 10;
  ASSERT_TRUE(physics_head_violation(steep).has_value());
  int wrong = 0;
  for (unsigned seed = 60; seed < 64; ++seed) {
    NetWeights w = random_weights(spec, seed, 3.0);
    project_monotone(w);
    w.out_b(0) = seed % 2 ? 2.0 : -2.0;  // a correction near +B or -B: the gate's slope matters
    for (auto win : windows_of(static_cast<std::size_t>(spec.history_length()), 200, seed + 500)) {
      CfState& x = win.back();
      x.s = steep.hi[1] + 0.3 * steep.ramp[1];  // on the ramp above the envelope
      const auto a = [&](const std::vector<CfState>& wn) {
        const CfState& c = wn.back();
        return physics_head_acceleration(steep, c.v, c.s, c.r(), correction_input(spec, w, wn));
      };
      std::vector<CfState> moved = win;
      moved.back().s += 0.05;
      wrong += a(moved) < a(win) ? 1 : 0;  // more gap, less acceleration: irrational
    }
  }
  EXPECT_GT(wrong, 0);
}

TEST(PhysicsHead, FilesMustKeepThePromise) {
  const NetSpec spec = test::physics_spec(1, 6, 4, 5, 4);
  NetWeights w = random_weights(spec, 71);
  project_monotone(w);
  const NetModel model("racer-phys", spec, w);
  const json good = model_to_json(model, json::object());
  const json& ph = good["params"]["spec"]["physics"];
  EXPECT_EQ(ph["law"], "ovrv");
  EXPECT_EQ(ph["bound"], 0.8);
  const LoadedModel loaded = model_from_json(good, "phys.json");
  EXPECT_EQ(loaded.model->kind(), "racer-phys");
  const auto win = windows_of(static_cast<std::size_t>(model.history_length()), 1, 72)[0];
  EXPECT_EQ(loaded.model->acceleration(win), model.acceleration(win));

  // tau = 0 (the OpenACC fits): no slope in v, so no fade in v, stored as null.
  NetSpec flat = spec;
  flat.physics = make_physics_head(0.25, 0.6, 4.0, 0.0, 0.8, {10, 12, -1.5}, {25, 40, 1.5});
  const json fj = model_to_json(NetModel("racer-phys", flat, w), json::object());
  EXPECT_TRUE(fj["params"]["spec"]["physics"]["ramp"]["v"].is_null());
  EXPECT_FALSE(std::isfinite(dynamic_cast<const NetModel&>(*model_from_json(fj, "f.json").model).spec().physics->ramp[0]));

  json doc = good;
  doc["params"]["spec"]["physics"]["ramp"]["s"] = 0.5;  // far steeper than k1 can absorb
  std::string e = load_error(doc, "steep.json");
  EXPECT_NE(e.find("steep.json"), std::string::npos) << e;
  EXPECT_NE(e.find("physics.ramp[s]"), std::string::npos) << e;
  EXPECT_NE(e.find("monotonicity"), std::string::npos) << e;
  doc = good;
  doc["params"]["spec"]["physics"]["k2"] = -0.1;
  EXPECT_NE(load_error(doc, "k2.json").find("physics.k2"), std::string::npos);
  doc = good;
  doc["params"]["spec"]["physics"]["law"] = "idm";
  EXPECT_NE(load_error(doc, "idm.json").find("physics.law"), std::string::npos);
  doc = good;
  doc["params"]["spec"]["physics"].erase("bound");
  EXPECT_NE(load_error(doc, "nob.json").find("bound"), std::string::npos);
  doc = good;
  doc["kind"] = "racer-m";  // a racer-m does not carry physics
  EXPECT_NE(load_error(doc, "m.json").find("only kind 'racer-phys'"), std::string::npos);
  doc = good;
  doc["params"]["spec"].erase("physics");  // nor does a racer-phys come without
  EXPECT_NE(load_error(doc, "none.json").find("spec.physics"), std::string::npos);
  doc = good;
  doc["params"]["weights"]["out_W"]["data"][0] = -0.5;  // the proof rests on the pattern
  EXPECT_NE(load_error(doc, "off.json").find("out_W"), std::string::npos);
  doc = good;
  doc["params"]["spec"]["seq_input"] = "levels";  // ... and on an LSTM that reads no level
  doc["params"]["spec"].erase("history_length");
  doc["params"]["spec"]["normalisation"].erase("increment_mean");
  EXPECT_NE(load_error(doc, "levels.json").find("spec.seq_input"), std::string::npos);
}

}  // namespace
}  // namespace racer
