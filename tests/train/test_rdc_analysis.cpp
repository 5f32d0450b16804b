// RDC violation rates on a hand-set network whose derivatives are known in closed form.
#include <gtest/gtest.h>

#include <cmath>

#include "train/rdc_analysis.h"
#include "train/weight_vector.h"

namespace racer {
namespace {

double sech2(double x) { return 1.0 / (std::cosh(x) * std::cosh(x)); }

// Unit normalisation so the net sees physical values. The X_phy branch makes
//   a = tanh(tanh(v - 1)) - tanh(tanh(v + 1)) + tanh(tanh(-r)) + [LSTM part]
// so da/dv > 0 exactly when v > 0 (the first two terms are mirror images), da/dr < 0 everywhere,
// and X_phy does not read s at all. The LSTM (hidden 1) reads only s, through its cell candidate:
// c_t = c_{t-1}/2 + tanh(s_t)/2, h = tanh(c)/2, and the merge adds tanh(-tanh(h)), so the total and
// window derivatives in s are negative while the X_phy one is exactly 0.
struct HandNet {
  NetSpec spec;
  NetWeights w;
  explicit HandNet(bool seq_sees_current) {
    spec.layers = 1;
    spec.hidden = 1;
    spec.seq_len = 2;
    spec.dense = 3;
    spec.merge = 4;
    spec.seq_sees_current = seq_sees_current;
    w = zero_weights(spec);
    w.lstm[0].W_ih(2, 0) = 1.0;  // gate order i, f, g, o: g reads s
    w.seq_W(0, 0) = 1.0;
    w.phy_W(0, 0) = 1.0, w.phy_b(0) = -1.0;  // tanh(v - 1)
    w.phy_W(1, 0) = 1.0, w.phy_b(1) = 1.0;   // tanh(v + 1)
    w.phy_W(2, 2) = -1.0;                    // tanh(-r)
    for (int j = 0; j < 3; ++j) w.merge_W(j, 3 + j) = 1.0;
    w.merge_W(3, 0) = -1.0;  // the sequence branch's first unit
    w.out_W << 1.0, -1.0, 1.0, 1.0;
  }
};

NetBatch points(const NetSpec& spec, const std::vector<double>& vs) {
  const int h = spec.history_length();
  NetBatch b;
  const auto n = static_cast<Eigen::Index>(vs.size());
  b.seq.resize(n, 4 * h);
  b.phy.resize(n, 3);
  b.target = Eigen::VectorXd::Zero(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const double v = vs[static_cast<std::size_t>(i)], s = 0.3 + 0.1 * static_cast<double>(i), r = 0.2;
    for (int j = 0; j < h; ++j) {
      b.seq(i, 4 * j + 0) = s - 0.05 * (h - 1 - j);
      b.seq(i, 4 * j + 1) = v;
      b.seq(i, 4 * j + 2) = v + r;
      b.seq(i, 4 * j + 3) = r;
    }
    b.phy.row(i) << v, s, r;
  }
  return b;
}

TEST(RdcRates, CountsStrictViolationsAndExtremes) {
  Eigen::MatrixXd d(4, 3);
  d << 0.1, 0.2, 0.3,   //
      -0.1, -0.2, 0.0,  //
      0.0, 0.0, -0.5,   //
      -0.3, 0.1, 0.1;
  const RdcRates r = rdc_rates(d);
  EXPECT_EQ(r.points, 4u);
  EXPECT_DOUBLE_EQ(r.dv_pct, 25.0);  // 0.0 is not a violation
  EXPECT_DOUBLE_EQ(r.ds_pct, 25.0);
  EXPECT_DOUBLE_EQ(r.dr_pct, 25.0);
  EXPECT_DOUBLE_EQ(r.max_dadv, 0.1);
  EXPECT_DOUBLE_EQ(r.min_dads, -0.2);
  EXPECT_DOUBLE_EQ(r.min_dadr, -0.5);
  EXPECT_THROW(rdc_rates(Eigen::MatrixXd(0, 3)), std::invalid_argument);
}

TEST(RdcAnalysis, HandSetNetHasTheKnownRates) {
  const HandNet net(true);
  const std::vector<double> vs{-2, -1, -0.5, 0.5, 1, 2, 3};
  const NetBatch b = points(net.spec, vs);
  const RdcReport r = rdc_analysis(net.spec, net.w, b);
  // X_phy: 4 of 7 points have v > 0; s is not read; da/dr < 0 everywhere.
  EXPECT_NEAR(r.phy.dv_pct, 400.0 / 7.0, 1e-9);
  EXPECT_EQ(r.phy.ds_pct, 0.0);
  EXPECT_EQ(r.phy.dr_pct, 100.0);
  // The closed form of the largest da/dv (at v = 0.5, the derivative peaks near the origin).
  double max_dv = -1e9;
  for (double v : vs) {
    max_dv = std::max(max_dv, sech2(std::tanh(v - 1)) * sech2(v - 1) - sech2(std::tanh(v + 1)) * sech2(v + 1));
  }
  EXPECT_NEAR(r.phy.max_dadv, max_dv, 1e-9);
  EXPECT_NEAR(r.phy.min_dadr, -sech2(std::tanh(-0.2)) * sech2(-0.2), 1e-9);
  // The LSTM reads s in the current row and in the whole window: negative total and window da/ds.
  EXPECT_EQ(r.total.ds_pct, 100.0);
  EXPECT_EQ(r.window.ds_pct, 100.0);
  EXPECT_LT(r.window.min_dads, r.total.min_dads);  // moving every row moves the LSTM state more
  // It reads neither v nor r, so those agree with X_phy.
  EXPECT_NEAR(r.total.dv_pct, r.phy.dv_pct, 1e-12);
  EXPECT_EQ(r.window.dr_pct, 100.0);
  const nlohmann::json j = to_json(r);
  EXPECT_EQ(j["total"]["viol_ds_pct"].get<double>(), 100.0);
  EXPECT_EQ(j["phy"]["points"].get<std::size_t>(), vs.size());
}

TEST(RdcAnalysis, PastOnlyWindowMakesTheTotalDerivativeTheXphyOne) {
  const HandNet net(false);
  const NetBatch b = points(net.spec, {-1, 0.5, 2});
  const RdcReport r = rdc_analysis(net.spec, net.w, b);
  EXPECT_EQ(r.total.ds_pct, 0.0);  // the current row is not in the LSTM's window any more
  EXPECT_EQ(r.phy.ds_pct, 0.0);
  EXPECT_EQ(r.window.ds_pct, 100.0);  // a persistent change still reaches the past rows
  EXPECT_DOUBLE_EQ(r.total.max_dadv, r.phy.max_dadv);
  EXPECT_DOUBLE_EQ(r.total.min_dadr, r.phy.min_dadr);
}

}  // namespace
}  // namespace racer
