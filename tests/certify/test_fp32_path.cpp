// certify's fp32 check (certify/fp32_path.h): a network rational by its sign pattern is proved on
// its fp32 path with the monotone kernels and refuted, with a concrete pair of states, when its dense
// layers run Eigen's approximate tanh; other networks are not claimed. And certify's default box is
// the one the runtime feeds the model.
#include <cmath>
#include <cstdio>
#include <string>

#include <gtest/gtest.h>

#include "certify/certify.h"
#include "certify/fp32_path.h"
#include "runtime/net_model.h"
#include "runtime/net_test_util.h"

namespace racer {
namespace {

// racer-m with its X_phy units saturating over most of the box: every unit reads s, v and r with
// the pattern's signs and a pre-activation spanning about [-9, 9] across s = 2..120 m, so the dense
// tanh works where Eigen's approximation is flat to within its own rounding.
NetModel saturating_pattern_net(NetPrecision precision) {
  NetSpec spec = test::small_spec(1, 4, 3, 6, 4, /*sees_current=*/false);
  spec.monotone = true;
  NetWeights w = test::random_weights(spec, 5, 1.0);
  for (Eigen::Index u = 0; u < w.phy_W.rows(); ++u) {
    w.phy_W(u, 0) = -0.3 - 0.1 * static_cast<double>(u);  // v: <= 0
    w.phy_W(u, 1) = 1.4 + 0.2 * static_cast<double>(u);   // s: >= 0 (z_s spans about 13 over the box)
    w.phy_W(u, 2) = 0.5;                                   // r: >= 0
    w.phy_b(u) = -2.0 + 0.7 * static_cast<double>(u);
  }
  w.merge_W.rightCols(spec.dense) = w.merge_W.rightCols(spec.dense).cwiseAbs() * 3.0;
  w.out_W = w.out_W.cwiseAbs();
  return NetModel("racer-m", spec, w, precision);
}

StateBox box() { return {{2.0, 0.0, -10.0}, {120.0, 40.0, 10.0}}; }

TEST(Fp32Path, APatternNetOnTheMonotoneKernelsIsProvedAndNothingStepsAgainstASign) {
  const NetModel net = saturating_pattern_net(NetPrecision::kFloat);
  const Fp32PathVerdict v = check_fp32_path(net, box(), HistoryClaim::kAny, 512, 3);
  EXPECT_EQ(v.status, Fp32PathVerdict::kProved) << v.argument;
  EXPECT_EQ(v.worst_wrong_way, 0.0);
  EXPECT_EQ(v.pairs, 512u * 3 * 32);
  EXPECT_FALSE(v.counterexample);
  // The double network given to the check is checked through its fp32 twin: the same verdict.
  EXPECT_EQ(check_fp32_path(saturating_pattern_net(NetPrecision::kDouble), box(), HistoryClaim::kAny, 512, 3).status,
            Fp32PathVerdict::kProved);
}

TEST(Fp32Path, ThePatternNetOnEigensApproximateTanhIsRefutedWithAConcretePair) {
  const NetModel net = saturating_pattern_net(NetPrecision::kFloatApproxTanh);
  const Fp32PathVerdict v = check_fp32_path(net, box(), HistoryClaim::kAny, 512, 3);
  ASSERT_EQ(v.status, Fp32PathVerdict::kRefuted) << v.argument;
  ASSERT_TRUE(v.counterexample);
  const Fp32Counterexample& c = *v.counterexample;
  EXPECT_GT(v.worst_wrong_way, 0.0);
  std::printf("Eigen's tanh: %s %.9g -> %.9g moves the command %.9g -> %.9g m/s^2 (worst of %zu pairs)\n",
              c.coordinate.c_str(), c.from, c.to, c.a_from, c.a_to, v.pairs);
  // The pair is real: the same model, asked again at the two states, moves against the sign.
  std::vector<CfState> from, to;
  for (const auto& r : c.window) from.push_back({r[0], r[1], r[2]});
  to = from;
  double CfState::*member = c.coordinate == "v" ? &CfState::v : c.coordinate == "s" ? &CfState::s : &CfState::vl;
  EXPECT_EQ(from.back().*member, c.from);
  to.back().*member = c.to;
  EXPECT_GT(c.to, c.from);
  const double a_from = net.acceleration(from), a_to = net.acceleration(to);
  EXPECT_EQ(a_from, c.a_from);
  EXPECT_EQ(a_to, c.a_to);
  if (c.coordinate == "v") {
    EXPECT_GT(a_to, a_from);
  } else {
    EXPECT_LT(a_to, a_from);
  }
  // certify() reports it and counts it as a refutation, though the double network is proved.
  CertifyOptions o;
  o.box = box();
  o.budget_s = 10;
  o.search_samples = 256;
  o.fp32_samples = 512;
  o.seed = 3;
  const CertifyReport rep = certify(net, o);
  for (const auto& verdict : rep.verdicts) EXPECT_EQ(verdict.status, ConstraintVerdict::kProved) << verdict.constraint;
  ASSERT_TRUE(rep.fp32);
  EXPECT_EQ(rep.fp32->status, Fp32PathVerdict::kRefuted);
  EXPECT_TRUE(rep.any_refuted());
  EXPECT_FALSE(rep.all_proved());
  EXPECT_EQ(rep.to_json()["fp32_path"]["status"], "refuted");
}

TEST(Fp32Path, ANetworkWithoutThePatternIsNotClaimed) {
  const NetSpec spec = test::small_spec(1, 4, 3, 6, 4, /*sees_current=*/true);
  const NetModel net("nn", spec, test::random_weights(spec, 9, 2.0));
  const Fp32PathVerdict v = check_fp32_path(net, box(), HistoryClaim::kAny, 128, 1);
  EXPECT_EQ(v.status, Fp32PathVerdict::kNotClaimed);
  EXPECT_NE(v.argument.find("not claimed"), std::string::npos) << v.argument;
  EXPECT_GE(v.worst_wrong_way, 0.0);
  std::printf("nn: worst step against a sign in fp32 %.3g m/s^2 over %zu pairs\n", v.worst_wrong_way, v.pairs);
}

}  // namespace
}  // namespace racer
