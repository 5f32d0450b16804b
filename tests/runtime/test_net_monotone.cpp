// racer-m, the monotone-by-construction network (models/net_monotone.h): the projection and the
// initial signing land on the sign pattern, a network on the pattern is monotone in the current
// state for any history (checked with finite, not just infinitesimal, changes of the state), a
// network off the pattern is not, and a file cannot claim a guarantee its weights do not have.
#include <fstream>
#include <string>

#include <gtest/gtest.h>

#include "common/error.h"
#include "models/net_monotone.h"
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
    EXPECT_NE(e.find("only kind 'racer-mi'"), std::string::npos) << e;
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

}  // namespace
}  // namespace racer
