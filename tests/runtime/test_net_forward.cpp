// The network runtime's forward pass: a hand-computed tiny network (cross-checked against PyTorch's
// nn.LSTM), agreement with an independent per-vehicle reference implementation, batch == single,
// both window layouts, and argument checking.
#include <cmath>
#include <limits>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "common/error.h"
#include "models/net_monotone.h"
#include "runtime/net_model.h"
#include "runtime/net_test_util.h"

namespace racer {
namespace {

using test::random_states;
using test::random_weights;
using test::reference_forward;
using test::small_spec;

// layers = 1, hidden = 1, seq_len = 2, dense = 1, merge = 1, with chosen weights.
struct Tiny {
  NetSpec spec;
  NetWeights w;
  explicit Tiny(bool sees_current) {
    spec = small_spec(1, 1, 2, 1, 1, sees_current);
    spec.seq_mean = {20, 10, 10, 0};
    spec.seq_std = {10, 5, 5, 1};
    spec.phy_mean = {10, 20, 0};
    spec.phy_std = {5, 10, 1};
    LstmLayerWeights l;
    l.W_ih.resize(4, 4);
    l.W_ih << 0.1, -0.2, 0.3, 0.05,  // i
        0.2, 0.1, -0.1, 0.0,          // f
        -0.3, 0.4, 0.2, 0.1,          // g
        0.05, 0.05, 0.05, 0.5;        // o
    l.W_hh.resize(4, 1);
    l.W_hh << 0.5, -0.4, 0.3, 0.2;
    l.b.resize(4);
    l.b << 0.1, 1.0, 0.0, -0.1;
    w.lstm = {l};
    w.seq_W = Eigen::MatrixXd::Constant(1, 1, 1.5);
    w.seq_b = Eigen::VectorXd::Constant(1, -0.2);
    w.phy_W.resize(1, 3);
    w.phy_W << 0.3, -0.6, 0.9;
    w.phy_b = Eigen::VectorXd::Constant(1, 0.1);
    w.merge_W.resize(1, 2);
    w.merge_W << 0.7, -1.1;
    w.merge_b = Eigen::VectorXd::Constant(1, 0.05);
    w.out_W = Eigen::MatrixXd::Constant(1, 1, 2.0);
    w.out_b = Eigen::VectorXd::Constant(1, -0.3);
  }
};

double sig(double x) { return 1.0 / (1.0 + std::exp(-x)); }

TEST(NetForward, TinyNetworkByHand) {
  const Tiny tiny(true);
  const NetModel model("nn", tiny.spec, tiny.w, NetPrecision::kDouble);
  const std::vector<CfState> history{{30, 12, 13}, {28, 14, 13}};

  // By hand, step by step (net_spec.h). z-scored rows [s, v, vl, r]:
  //   t0: ((30-20)/10, (12-10)/5, (13-10)/5, (1-0)/1) = (1, 0.4, 0.6, 1)
  //   t1: ((28-20)/10, (14-10)/5, (13-10)/5, (-1-0)/1) = (0.8, 0.8, 0.6, -1)
  const double x0[4] = {1.0, 0.4, 0.6, 1.0}, x1[4] = {0.8, 0.8, 0.6, -1.0};
  auto z = [&](int gate, const double* x, double h) {
    double acc = tiny.w.lstm[0].b(gate) + tiny.w.lstm[0].W_hh(gate, 0) * h;
    for (int k = 0; k < 4; ++k) acc += tiny.w.lstm[0].W_ih(gate, k) * x[k];
    return acc;
  };
  // t0 from h = c = 0:  z_i = 0.1 - 0.08 + 0.18 + 0.05 + 0.1 = 0.35
  //   z_f = 0.2 + 0.04 - 0.06 + 0 + 1.0 = 1.18,  z_g = -0.3 + 0.16 + 0.12 + 0.1 + 0 = 0.08,
  //   z_o = 0.05 + 0.02 + 0.03 + 0.5 - 0.1 = 0.5
  EXPECT_NEAR(z(0, x0, 0.0), 0.35, 1e-15);
  EXPECT_NEAR(z(1, x0, 0.0), 1.18, 1e-15);
  EXPECT_NEAR(z(2, x0, 0.0), 0.08, 1e-15);
  EXPECT_NEAR(z(3, x0, 0.0), 0.5, 1e-15);
  const double c0 = sig(0.35) * std::tanh(0.08);  // f * c_prev vanishes: c_prev = 0
  const double h0 = sig(0.5) * std::tanh(c0);
  const double c1 = sig(z(1, x1, h0)) * c0 + sig(z(0, x1, h0)) * std::tanh(z(2, x1, h0));
  const double h1 = sig(z(3, x1, h0)) * std::tanh(c1);
  // X_phy = ((14-10)/5, (28-20)/10, (-1-0)/1) = (0.8, 0.8, -1)
  const double seq = std::tanh(1.5 * h1 - 0.2);
  const double phy = std::tanh(0.3 * 0.8 - 0.6 * 0.8 + 0.9 * -1.0 + 0.1);
  const double expected = 2.0 * std::tanh(0.7 * seq - 1.1 * phy + 0.05) - 0.3;

  EXPECT_NEAR(model.acceleration(history), expected, 1e-14);
  // The same network in PyTorch (torch.nn.LSTM, float64, these weights; gate order i, f, g, o)
  // gives 1.032589615880183, an independent check of the gate layout.
  EXPECT_NEAR(model.acceleration(history), 1.032589615880183, 1e-14);
}

TEST(NetForward, TinyPastOnlyNetworkMatchesPyTorch) {
  // Past-only: three states; the LSTM reads the first two, X_phy the third (same PyTorch script).
  const Tiny tiny(false);
  const NetModel model("racer-past", tiny.spec, tiny.w, NetPrecision::kDouble);
  ASSERT_EQ(model.history_length(), 3);
  const std::vector<CfState> history{{30, 12, 13}, {28, 14, 13}, {26, 15, 12}};
  EXPECT_NEAR(model.acceleration(history), 1.253925779889415, 1e-14);
}

TEST(NetForward, MatchesReferenceImplementation) {
  for (const int layout : {0, 1, 2}) {  // LSTM reads: the current row too, past rows only, the changes
    const NetSpec spec = layout == 2 ? test::increments_spec(3, 7, 5, 6, 4) : small_spec(3, 7, 5, 6, 4, layout == 0);
    NetWeights w = random_weights(spec, 11, 3.0);  // scale 3: saturated gates too
    if (layout == 2) project_monotone(w);           // only racer-mi reads changes, and it is monotone
    NetSpec model_spec = spec;
    model_spec.monotone = layout == 2;
    const NetModel model(layout == 2 ? "racer-mi" : "racer", model_spec, w, NetPrecision::kDouble);
    const std::size_t hl = static_cast<std::size_t>(model.history_length());
    for (unsigned trial = 0; trial < 20; ++trial) {
      const std::vector<CfState> win = random_states(hl, 100 + trial);
      EXPECT_NEAR(model.acceleration(win), reference_forward(spec, w, win), 1e-13) << "layout " << layout << " trial " << trial;
    }
  }
}

TEST(NetForward, BatchEqualsSingleAcrossBlocks) {
  // 300 vehicles spans several internal blocks, including a partial last one.
  const NetSpec spec = small_spec(2, 16, 10, 8, 8, true);
  const NetWeights w = random_weights(spec, 5, 2.0);
  const NetModel model("nn", spec, w, NetPrecision::kDouble);
  const std::size_t n = 300, hl = static_cast<std::size_t>(model.history_length());
  const std::vector<CfState> histories = random_states(n * hl, 9);
  std::vector<double> batch(n);
  model.acceleration_batch(histories, batch);
  double spread = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    const std::span<const CfState> win(histories.data() + i * hl, hl);
    ASSERT_NEAR(batch[i], model.acceleration(win), 1e-12) << "vehicle " << i;
    const std::vector<CfState> copy(win.begin(), win.end());
    ASSERT_NEAR(batch[i], reference_forward(spec, w, copy), 1e-12) << "vehicle " << i;
    spread = std::max(spread, std::abs(batch[i] - batch[0]));
  }
  EXPECT_GT(spread, 1e-3);  // the vehicles really differ, so a mix-up of columns would show
  // Empty batch: nothing to do, nothing thrown.
  model.acceleration_batch({}, {});
}

TEST(NetForward, PastOnlyWindowSeesCurrentStateOnlyThroughXphy) {
  const NetSpec spec = small_spec(2, 5, 4, 3, 3, false);
  NetWeights w = random_weights(spec, 21, 1.5);
  const NetModel model("racer-past", spec, w, NetPrecision::kDouble);
  ASSERT_EQ(model.history_length(), spec.seq_len + 1);

  std::vector<CfState> win = random_states(5, 3);
  std::vector<CfState> changed = win;
  changed.back() = {changed.back().s + 7.0, changed.back().v - 2.0, changed.back().vl + 1.0};
  // The LSTM state is that of rows 0..L-1, identical for both windows; the output must be exactly
  // the head applied to that state and each window's own current row.
  const Eigen::VectorXd h = test::reference_lstm(spec, w, win);
  EXPECT_NEAR(model.acceleration(win), test::reference_head(spec, w, h, win.back()), 1e-13);
  EXPECT_NEAR(model.acceleration(changed), test::reference_head(spec, w, h, changed.back()), 1e-13);
  EXPECT_GT(std::abs(model.acceleration(changed) - model.acceleration(win)), 1e-4);

  // With the physical branch switched off, the current row has no path to the output at all...
  w.phy_W.setZero();
  const NetModel blind("racer-past", spec, w, NetPrecision::kDouble);
  EXPECT_EQ(blind.acceleration(changed), blind.acceleration(win));
  // ... while the oldest row does (the LSTM reads it).
  std::vector<CfState> older = win;
  older.front().s += 7.0;
  EXPECT_GT(std::abs(blind.acceleration(older) - blind.acceleration(win)), 1e-6);

  // In the paper's layout the LSTM reads the current row, so the same change is visible.
  NetSpec sees = spec;
  sees.seq_sees_current = true;
  const NetModel seeing("racer", sees, w, NetPrecision::kDouble);
  const std::vector<CfState> last4(win.begin() + 1, win.end()), last4c(changed.begin() + 1, changed.end());
  EXPECT_GT(std::abs(seeing.acceleration(last4c) - seeing.acceleration(last4)), 1e-6);
}

TEST(NetForward, RejectsWrongHistorySizes) {
  const NetSpec spec = small_spec(1, 4, 3, 2, 2, true);
  const NetModel model("nn", spec, random_weights(spec, 1), NetPrecision::kDouble);
  const std::vector<CfState> two = random_states(2, 1), seven = random_states(7, 1);
  EXPECT_THROW((void)model.acceleration(two), std::invalid_argument);
  std::vector<double> out(2);
  EXPECT_THROW(model.acceleration_batch(seven, out), std::invalid_argument);
}

TEST(NetForward, NonFiniteInputGivesNonFiniteOutputWithoutThrowing) {
  // The SUMO controller's NaN guard relies on a NaN reaching the output rather than an exception.
  const NetSpec spec = small_spec(1, 4, 3, 2, 2, true);
  const NetModel model("nn", spec, random_weights(spec, 1), NetPrecision::kDouble);
  std::vector<CfState> win = random_states(3, 2);
  win[1].v = std::nan("");
  EXPECT_TRUE(std::isnan(model.acceleration(win)));

  // In a batch, one vehicle's NaN stays in its own column: the others are unaffected (bit for bit),
  // so the controller can release just that vehicle.
  const std::size_t n = 5;
  std::vector<CfState> histories = random_states(n * 3, 3);
  std::vector<double> clean(n), dirty(n);
  model.acceleration_batch(histories, clean);
  histories[2 * 3 + 2].s = std::numeric_limits<double>::infinity();
  model.acceleration_batch(histories, dirty);
  for (std::size_t i = 0; i < n; ++i) {
    if (i == 2) {
      EXPECT_FALSE(std::isfinite(dirty[i]) && dirty[i] == clean[i]);
    } else {
      EXPECT_EQ(dirty[i], clean[i]) << "vehicle " << i;
    }
  }
}

TEST(NetForward, ConcurrentCallsAgreeWithSerial) {
  // Both precisions; the fp32 model also with a worker pool the two callers contend for (one of
  // them then runs its call on its own thread).
  for (const NetPrecision precision : {NetPrecision::kDouble, NetPrecision::kFloat}) {
    const NetSpec spec = small_spec(2, 16, 6, 8, 8, true);
    NetModel model("nn", spec, random_weights(spec, 8), precision);
    if (precision == NetPrecision::kFloat) model.set_threads(2);
    const std::size_t n = 400, hl = static_cast<std::size_t>(model.history_length());
    const std::vector<CfState> histories = random_states(n * hl, 4);
    std::vector<double> serial(n);
    model.acceleration_batch(histories, serial);
    std::vector<double> a(n), b(n);
    std::thread ta([&] { for (int k = 0; k < 20; ++k) model.acceleration_batch(histories, a); });
    std::thread tb([&] { for (int k = 0; k < 20; ++k) model.acceleration_batch(histories, b); });
    ta.join();
    tb.join();
    EXPECT_EQ(a, serial);
    EXPECT_EQ(b, serial);
  }
}

TEST(NetForward, CloneAndAccessors) {
  const NetSpec spec = small_spec(2, 3, 4, 2, 2, false);
  const NetWeights w = random_weights(spec, 2);
  const NetModel model("racer-past", spec, w, NetPrecision::kDouble);
  const auto copy = model.clone();
  EXPECT_EQ(copy->kind(), "racer-past");
  EXPECT_EQ(copy->history_length(), 5);
  const std::vector<CfState> win = random_states(5, 6);
  EXPECT_EQ(copy->acceleration(win), model.acceleration(win));
  EXPECT_EQ(model.spec().hidden, 3);
  EXPECT_EQ(model.weights().lstm[1].W_hh, w.lstm[1].W_hh);
}

TEST(NetForward, ConstructorValidatesShapesAndKind) {
  const NetSpec spec = small_spec(2, 3, 4, 2, 2, true);
  const NetWeights good = random_weights(spec, 2);
  auto message = [&](const std::string& kind, const NetSpec& s, const NetWeights& w) -> std::string {
    try {
      NetModel m(kind, s, w, NetPrecision::kDouble);
    } catch (const InputError& e) {
      return e.what();
    }
    return "(no error)";
  };
  NetWeights bad = good;
  bad.lstm[1].W_hh.resize(12, 2);
  EXPECT_NE(message("nn", spec, bad).find("weights.lstm[1].W_hh': expected 12x3, got 12x2"), std::string::npos)
      << message("nn", spec, bad);
  bad = good;
  bad.merge_W(0, 1) = std::nan("");
  EXPECT_NE(message("nn", spec, bad).find("weights.merge_W': must be finite"), std::string::npos);
  bad = good;
  bad.lstm.pop_back();
  EXPECT_NE(message("nn", spec, bad).find("weights.lstm': has 1 layers, but spec.layers is 2"), std::string::npos);
  EXPECT_NE(message("lstm", spec, good).find("'lstm' is not a network kind"), std::string::npos);
  EXPECT_NE(message("racer-past", spec, good).find("seq_sees_current"), std::string::npos);
  NetSpec zero_std = spec;
  zero_std.phy_std[2] = 0.0;
  EXPECT_NE(message("nn", zero_std, good).find("spec.normalisation.phy_std[2]"), std::string::npos);
  EXPECT_EQ(message("pinn", spec, good), "(no error)");
}

}  // namespace
}  // namespace racer
