// certify(): proofs, refutations and their counterexamples, OVRV's exact verdicts, the box syntax,
// and the kinds it refuses.
#include <cmath>

#include <gtest/gtest.h>

#include "certify/certify.h"
#include "certify/counterexample_search.h"
#include "certify/net_bounds.h"
#include "common/error.h"
#include "models/idm.h"
#include "models/ovrv.h"
#include "models/physics_head.h"
#include "models/acc.h"
#include "models/net_monotone.h"
#include "runtime/net_model.h"
#include "runtime/support_blend.h"
#include "runtime/net_test_util.h"
#include "certify_test_nets.h"

namespace racer {
namespace {

// Rational by construction with a past-only window: phy_W's v column <= 0, its s and r columns
// >= 0, the phy half of merge_W >= 0 and out_W >= 0 (tanh' > 0 keeps every sign on the way).
NetWeights sign_projected(const NetSpec& spec, unsigned seed) {
  NetWeights w = test::random_weights(spec, seed, 2.0);
  w.phy_W.col(0) = w.phy_W.col(0).cwiseMin(0.0);
  w.phy_W.col(1) = w.phy_W.col(1).cwiseMax(0.0);
  w.phy_W.col(2) = w.phy_W.col(2).cwiseMax(0.0);
  w.merge_W.rightCols(spec.dense) = w.merge_W.rightCols(spec.dense).cwiseMax(0.0);
  w.out_W = w.out_W.cwiseMax(0.0);
  return w;
}

CertifyOptions quick() {
  CertifyOptions o;
  o.budget_s = 10;
  o.search_samples = 512;
  return o;
}

TEST(Certify, SignProjectedPastOnlyNetIsProvedAtTheRootBox) {
  // ... and a streaming one (racer-s), bounded for every LSTM state.
  for (const auto& [layers, streaming] : {std::pair{1, false}, std::pair{2, false}, std::pair{2, true}}) {
    NetSpec spec = test::small_spec(layers, 8, 5, 6, 5, /*sees_current=*/false);
    spec.streaming = streaming;
    spec.monotone = streaming;  // racer-s must say so; racer-past may not
    const NetModel model(streaming ? "racer-s" : "racer-past", spec, sign_projected(spec, 11 + static_cast<unsigned>(layers)));
    for (HistoryClaim claim : {HistoryClaim::kAny, HistoryClaim::kBox}) {
      CertifyOptions o = quick();
      o.history = claim;
      const CertifyReport rep = certify(model, o);
      ASSERT_EQ(rep.verdicts.size(), 6u);
      EXPECT_TRUE(rep.all_proved());
      EXPECT_EQ(rep.boxes, 1u);
      EXPECT_EQ(rep.claim.find("every LSTM state") != std::string::npos, spec.streaming) << rep.claim;
      for (const auto& v : rep.verdicts) {
        EXPECT_EQ(v.status, ConstraintVerdict::kProved) << v.constraint << " " << v.derivative;
        EXPECT_EQ(v.boxes, 1u);
        EXPECT_EQ(v.proved_fraction, 1.0);
        EXPECT_FALSE(v.counterexample.has_value());
        if (v.constraint == "da/dv<=0") EXPECT_LE(v.bound, 0.0);
        else EXPECT_GE(v.bound, 0.0);
      }
    }
  }
}

// racer-phys: the calibrated OVRV plus racer-m's network as a bounded, fading correction. The
// proof at the root box holds with margin: half of each physics slope survives the fade.
TEST(Certify, PhysicsHeadIsProvedAtTheRootBoxWithHalfThePhysicsSlopeToSpare) {
  for (int layers : {1, 2}) {
    const NetSpec spec = test::physics_spec(layers, 8, 5, 6, 5);
    const PhysicsHead& h = *spec.physics;
    NetWeights w = sign_projected(spec, 31 + static_cast<unsigned>(layers));
    w.out_b(0) = 3.0;  // a correction pressed against its bound
    const NetModel model("racer-phys", spec, w);
    for (HistoryClaim claim : {HistoryClaim::kAny, HistoryClaim::kBox}) {
      CertifyOptions o = quick();
      o.history = claim;
      const CertifyReport rep = certify(model, o);
      EXPECT_TRUE(rep.all_proved());
      EXPECT_EQ(rep.boxes, 1u);
      EXPECT_NE(rep.claim.find("persistent change of state"), std::string::npos) << rep.claim;
      for (const auto& v : rep.verdicts) {
        const double margin = v.constraint == "da/dv<=0" ? -v.bound / (h.k1 * h.tau)
                              : v.constraint == "da/ds>=0" ? v.bound / h.k1
                                                           : v.bound / h.k2;
        EXPECT_GE(margin, 1 - kFadeShare - 1e-9) << v.constraint << " " << v.derivative << " bound " << v.bound;
      }
    }
  }
}

// The control: the same network under ramps ten times steeper than the slope budget (a head no file
// may carry) is not provable: the bounds see that the gate's slope can beat the physics'.
TEST(Certify, APhysicsHeadFadingFasterThanThePhysicsAllowsIsNotProvable) {
  NetSpec spec = test::physics_spec(1, 8, 5, 6, 5);
  for (double& w : spec.physics->ramp) w /= 10;
  NetWeights w = sign_projected(spec, 33);
  w.out_b(0) = 3.0;
  NetBounder bounder(spec, w, HistoryClaim::kAny, default_state_box());
  const NetDerivativeBounds b = bounder.bounds(default_state_box());
  EXPECT_LT(b.d[kTotalDerivative][1].lo, 0.0);  // da/ds >= 0 not shown
  EXPECT_LT(b.d[kTotalDerivative][2].lo, 0.0);  // da/dr >= 0 not shown
  EXPECT_GT(b.d[kTotalDerivative][0].hi, 0.0);  // da/dv <= 0 not shown
}

// racer-phys on the car's ACC law: the correction enters the gap law inside the arbitration. Proved
// at the root box for any history, whatever piece acts; and the bounds are not vacuous: the same
// head over weights off the sign pattern cannot be proved.
TEST(Certify, AccPhysicsHeadIsProvedAndAHeadOverAnUnsignedNetIsNot) {
  NetSpec spec = test::physics_spec(1, 8, 5, 6, 5);
  AccParams law;
  law.v_set = 25.0;
  spec.physics = make_acc_physics_head(law, 0.8, spec.physics->lo, spec.physics->hi);
  for (double bias : {0.0, 3.0}) {  // a correction at rest, and one pressed against its bound
    NetWeights w = sign_projected(spec, 35);
    w.out_b(0) = bias;
    const NetModel model("racer-phys", spec, w);
    for (HistoryClaim claim : {HistoryClaim::kAny, HistoryClaim::kBox}) {
      CertifyOptions o = quick();
      o.history = claim;
      const CertifyReport rep = certify(model, o);
      EXPECT_TRUE(rep.all_proved()) << "bias " << bias;
      for (const auto& v : rep.verdicts) {
        if (v.constraint == "da/dv<=0") EXPECT_LE(v.bound, 0.0);
        else EXPECT_GE(v.bound, 0.0);
      }
    }
  }
  NetWeights unsigned_w = test::random_weights(spec, 36, 2.0);
  NetBounder bounder(spec, unsigned_w, HistoryClaim::kAny, default_state_box());
  const NetDerivativeBounds b = bounder.bounds(default_state_box());
  EXPECT_TRUE(b.d[kTotalDerivative][0].hi > 0 || b.d[kTotalDerivative][1].lo < 0 || b.d[kTotalDerivative][2].lo < 0);
}

TEST(Certify, ChangeReadingMonotoneNetIsProvedForXphyAndSaysItIsThePersistentDerivative) {
  NetSpec spec = test::increments_spec(2, 8, 5, 6, 5);
  spec.monotone = true;
  const NetModel model("racer-mi", spec, sign_projected(spec, 17));
  for (HistoryClaim claim : {HistoryClaim::kAny, HistoryClaim::kBox}) {
    CertifyOptions o = quick();
    o.history = claim;
    o.derivatives = DerivativeSet::kPhy;
    const CertifyReport rep = certify(model, o);
    ASSERT_EQ(rep.verdicts.size(), 3u);
    EXPECT_TRUE(rep.all_proved());
    EXPECT_EQ(rep.boxes, 1u);
    EXPECT_NE(rep.claim.find("persistent change of state"), std::string::npos) << rep.claim;
  }
}

TEST(Certify, OvrvVerdictsAreExact) {
  OvrvParams p;
  p.k1 = 0.08;
  p.k2 = 0.4;
  p.tau = 1.2;
  const CertifyReport ok = certify(OvrvModel(p), quick());
  EXPECT_TRUE(ok.all_proved());
  EXPECT_DOUBLE_EQ(ok.verdicts[0].bound, -p.k1 * p.tau);
  EXPECT_DOUBLE_EQ(ok.verdicts[1].bound, p.k1);
  EXPECT_DOUBLE_EQ(ok.verdicts[2].bound, p.k2);

  p.k2 = -0.2;
  const CertifyReport bad = certify(OvrvModel(p), quick());
  EXPECT_FALSE(bad.all_proved());
  for (const auto& v : bad.verdicts) {
    if (v.constraint != "da/dr>=0") {
      EXPECT_EQ(v.status, ConstraintVerdict::kProved);
      continue;
    }
    ASSERT_EQ(v.status, ConstraintVerdict::kRefuted);
    ASSERT_TRUE(v.counterexample.has_value());
    const auto& c = *v.counterexample;
    EXPECT_DOUBLE_EQ(c.derivative, -0.2);
    EXPECT_NEAR(c.fd_derivative, -0.2, 1e-8);
    EXPECT_TRUE(c.fd_agrees);
    EXPECT_DOUBLE_EQ(c.s, 61.0);  // the default box's centre
    EXPECT_DOUBLE_EQ(c.v, 20.0);
    EXPECT_NEAR(c.r, 0.0, 1e-12);
    ASSERT_EQ(c.window.size(), 1u);
  }
}

TEST(Certify, UnconstrainedNetIsRefutedWithConfirmedCounterexamples) {
  for (bool sees_current : {true, false}) {
    const NetSpec spec = test::small_spec(2, 8, 5, 6, 5, sees_current);
    const NetModel model("nn", spec, test::random_weights(spec, 5, 2.0));
    const CertifyReport rep = certify(model, quick());
    ASSERT_TRUE(rep.any_refuted());
    for (const auto& v : rep.verdicts) {
      if (v.status != ConstraintVerdict::kRefuted) continue;
      ASSERT_TRUE(v.counterexample.has_value());
      const auto& c = *v.counterexample;
      const int dir = v.constraint == "da/dv<=0" ? 0 : v.constraint == "da/ds>=0" ? 1 : 2;
      EXPECT_GT(violation(dir, c.derivative), kViolationTol);
      EXPECT_GT(violation(dir, c.fd_derivative), 0.0) << c.fd_method;
      EXPECT_TRUE(c.fd_agrees);
      EXPECT_NEAR(c.fd_derivative, c.derivative, 1e-5 + 1e-4 * std::fabs(c.derivative));
      // The window is the model's, ends in the reported state, and the exact derivative reproduces.
      ASSERT_EQ(c.window.size(), static_cast<std::size_t>(model.history_length()));
      EXPECT_EQ(c.window.back()[0], c.s);
      EXPECT_EQ(c.window.back()[1], c.v);
      EXPECT_DOUBLE_EQ(c.window.back()[2] - c.window.back()[1], c.r);
      std::vector<CfState> win;
      for (const auto& r : c.window) win.push_back({r[0], r[1], r[2]});
      const Eigen::MatrixXd d =
          window_derivatives(spec, model.weights(), win, v.derivative == "total" ? kTotalDerivative : kPhyDerivative);
      EXPECT_DOUBLE_EQ(d(0, dir), c.derivative);
      // Inside the box.
      const StateBox b = default_state_box();
      EXPECT_TRUE(c.s >= b.lo[0] && c.s <= b.hi[0] && c.v >= b.lo[1] && c.v <= b.hi[1]);
      EXPECT_TRUE(c.r >= b.lo[2] - 1e-9 && c.r <= b.hi[2] + 1e-9);
    }
    const nlohmann::json j = rep.to_json();
    EXPECT_EQ(j["verdicts"].size(), 6u);
    EXPECT_FALSE(j["all_proved"].get<bool>());
  }
}

TEST(Certify, BoxHistoryCounterexamplesKeepTheirHistoryInTheBox) {
  const NetSpec spec = test::small_spec(1, 8, 5, 6, 5, true);
  const NetModel model("nn", spec, test::random_weights(spec, 9, 2.0));
  CertifyOptions o = quick();
  o.history = HistoryClaim::kBox;
  o.box = parse_state_box("s=5:50,v=2:30,r=-3:3");
  const CertifyReport rep = certify(model, o);
  ASSERT_TRUE(rep.any_refuted());
  for (const auto& v : rep.verdicts)
    if (v.counterexample)
      for (const auto& r : v.counterexample->window) {
        EXPECT_TRUE(r[0] >= 5 && r[0] <= 50);
        EXPECT_TRUE(r[1] >= 2 && r[1] <= 30);
        EXPECT_TRUE(r[2] - r[1] >= -3 - 1e-9 && r[2] - r[1] <= 3 + 1e-9);
      }
}

// ---- beyond the root box ----

TEST(Certify, ProofThatNeedsSplittingIsFoundBelowTheRootBox) {
  const NetModel model = test::split_needing_net();
  CertifyOptions o = quick();
  // The root box's own bound is inconclusive for da/ds (and exact 0 for da/dv, da/dr)...
  NetBounder bounder(model.spec(), model.weights(), o.history, o.box);
  const NetDerivativeBounds root = bounder.bounds(o.box);
  ASSERT_LT(root.d[kTotalDerivative][1].lo, 0.0);
  EXPECT_EQ(root.d[kTotalDerivative][0].hi, 0.0);
  EXPECT_EQ(root.d[kTotalDerivative][2].lo, 0.0);
  // ...while the exact derivative is positive everywhere (a grid over s).
  for (double s = 2; s <= 120; s += 0.5) {
    const std::vector<CfState> win(4, CfState{s, 20, 20});
    ASSERT_GT(window_derivatives(model.spec(), model.weights(), win, kTotalDerivative)(0, 1), 0.0) << s;
  }
  const CertifyReport rep = certify(model, o);
  EXPECT_TRUE(rep.all_proved());
  EXPECT_GT(rep.boxes, 1u);
  for (const auto& v : rep.verdicts) {
    EXPECT_EQ(v.status, ConstraintVerdict::kProved) << v.constraint << " " << v.derivative;
    EXPECT_EQ(v.proved_fraction, 1.0);
    EXPECT_FALSE(v.counterexample.has_value());
    if (v.constraint == "da/ds>=0") {
      EXPECT_GT(v.boxes, 1u) << v.derivative;  // decided below the root box
      EXPECT_GE(v.bound, 0.0);
      EXPECT_GE(v.box_bound, 0.0);  // every leaf proved: the bound over the whole box holds
    } else {
      EXPECT_EQ(v.boxes, 1u) << v.constraint;  // proved at the root box
    }
  }
}

TEST(Certify, BoxLimitAndBudgetLeaveTheVerdictUnknownNotProved) {
  const NetModel model = test::split_needing_net();
  CertifyOptions boxes = quick();
  boxes.max_boxes = 3;  // the root and one split: not enough
  CertifyOptions budget = quick();
  budget.budget_s = 1e-6;  // the search's first batch runs, branch-and-bound never starts
  for (const CertifyOptions& o : {boxes, budget}) {
    const CertifyReport rep = certify(model, o);
    EXPECT_FALSE(rep.all_proved());
    EXPECT_FALSE(rep.any_refuted());
    EXPECT_LE(rep.boxes, o.max_boxes);
    for (const auto& v : rep.verdicts) {
      if (v.constraint != "da/ds>=0") {
        EXPECT_EQ(v.status, ConstraintVerdict::kProved) << v.constraint;
        continue;
      }
      EXPECT_EQ(v.status, ConstraintVerdict::kUnknown) << v.derivative;
      EXPECT_LT(v.proved_fraction, 1.0);
      EXPECT_LT(v.box_bound, 0.0);  // the bound over the unproved leaves is what fails
      EXPECT_GT(v.centre_bound, 0.0);  // ... and the centre alone proves: splitting further would help
      EXPECT_FALSE(v.counterexample.has_value());
    }
  }
}

TEST(Certify, InBoxHistoryClaimProvesWhatAnyHistoryCannot) {
  const NetModel model = test::history_sign_net();
  CertifyOptions o = quick();
  o.box = parse_state_box("s=10:40,v=5:25,r=-2:2");
  o.derivatives = DerivativeSet::kTotal;
  o.max_boxes = 400;

  o.history = HistoryClaim::kBox;
  const CertifyReport in_box = certify(model, o);
  EXPECT_TRUE(in_box.all_proved());
  for (const auto& v : in_box.verdicts) EXPECT_EQ(v.status, ConstraintVerdict::kProved) << v.constraint;

  o.history = HistoryClaim::kAny;
  const CertifyReport any = certify(model, o);
  EXPECT_FALSE(any.all_proved());
  for (const auto& v : any.verdicts) {
    if (v.constraint != "da/ds>=0") {
      EXPECT_EQ(v.status, ConstraintVerdict::kProved) << v.constraint;  // the LSTM does not read v, vl, r
      continue;
    }
    EXPECT_NE(v.status, ConstraintVerdict::kProved);
    // Even at the box's centre state alone the bound fails: the history, not the box, is the limit.
    EXPECT_LT(v.centre_bound, 0.0);
  }
  // And the claim is not just loose: an out-of-box history (s far below the box, so g < 0 and the
  // cell state negative) really makes da/ds negative at an in-box state.
  std::vector<CfState> win{{-400, 15, 15}, {-400, 15, 15}, {25, 15, 15}, {25, 15, 15}};
  EXPECT_LT(window_derivatives(model.spec(), model.weights(), win, kTotalDerivative)(0, 1), 0.0);
  win = {{25, 15, 15}, {25, 15, 15}, {25, 15, 15}, {25, 15, 15}};
  EXPECT_GT(window_derivatives(model.spec(), model.weights(), win, kTotalDerivative)(0, 1), 0.0);
}

TEST(Certify, OtherKindsAreAnInputError) {
  try {
    certify(IdmModel(IdmParams{}), quick());
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("certify supports ovrv, acc and network models"), std::string::npos) << e.what();
  }
}

TEST(StateBoxText, ParsesGoodTextAndNamesTheOptionOnBadText) {
  const StateBox b = parse_state_box("s=2:120,v=0:40,r=-10:10");
  EXPECT_EQ(b.lo, (std::array<double, 3>{2, 0, -10}));
  EXPECT_EQ(b.hi, (std::array<double, 3>{120, 40, 10}));
  const StateBox partial = parse_state_box("v=5:5,r=-1.5:2e0");
  EXPECT_EQ(partial.lo[0], 2.0);  // s keeps the default
  EXPECT_EQ(partial.lo[1], 5.0);
  EXPECT_EQ(partial.hi[1], 5.0);
  EXPECT_EQ(partial.lo[2], -1.5);
  EXPECT_EQ(partial.hi[2], 2.0);
  for (const char* text : {"", "s", "s=1", "s=:3", "s=1:", "s=3:1", "x=1:2", "s=1:2,s=3:4", "s=nan:3", "s=1:inf",
                           "s=1:2,", "s=1:2x", "v=0:40;r=1:2"}) {
    try {
      parse_state_box(text);
      FAIL() << "accepted '" << text << "'";
    } catch (const InputError& e) {
      EXPECT_EQ(e.field(), "--box") << text;
    }
  }
}

TEST(Certify, AccLawIsProvedExactly) {
  AccParams p;
  const AccModel acc(p);
  const CertifyReport rep = certify(acc, quick());
  EXPECT_TRUE(rep.all_proved());
  EXPECT_EQ(rep.kind, "acc");
}

TEST(Certify, BlendedModelIsProvedOverEveryStateThroughItsLearnedPartsEnvelope) {
  NetSpec spec = test::small_spec(1, 6, 5, 4, 4, false);
  spec.monotone = true;
  NetWeights w = test::random_weights(spec, 4, 3.0);
  project_monotone(w);
  SupportBlend b;
  b.envelope.s_min = 3;
  b.envelope.s_max = 60;
  b.envelope.v_min = 0;
  b.envelope.v_max = 30;
  b.envelope.r_min = -3;
  b.envelope.r_max = 3;
  std::vector<double> v{10, 11, 12}, z{0, 0.1, -0.1};
  const auto ramps = SupportBlend::ramps(b.physics, b.band);
  SupportGridSpec grid;
  grid.min_count = 1;
  b.support = SupportGrid::from_samples(grid, v, z, ramps[0], ramps[1]);
  const SupportBlendModel m(std::make_unique<NetModel>("racer-m", spec, w), b);
  const CertifyReport rep = certify(m, quick());
  EXPECT_TRUE(rep.all_proved()) << rep.claim;
  EXPECT_NE(rep.claim.find("every state"), std::string::npos) << rep.claim;
  EXPECT_NE(rep.claim.find("s 3..60 m"), std::string::npos) << rep.claim;  // the envelope box, not the default
}

}  // namespace
}  // namespace racer
