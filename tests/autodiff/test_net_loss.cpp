// The network (net/net_eval.h) and its losses (train/net_loss.h): predictions against an independent scalar
// implementation and a hand-computed case, input derivatives against central differences of
// net_predict, and the full NN / PINN / RACER loss gradient w.r.t. every weight against central
// differences, for every RDC derivative (X_phy, total, whole window) and every window layout.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <ostream>
#include <functional>
#include <random>
#include <string>

#include "grad_check.h"
#include "models/net_monotone.h"
#include "net/net_eval.h"
#include "train/net_loss.h"

namespace racer {
namespace {

using racer::test::random_matrix;

// increments: racer-mi's change-reading LSTM (implies sees_current). physics: racer-phys's head
// (past-only), with an envelope inside random_batch's states so they fall inside, on the ramps and
// beyond them.
// The ACC law racer-phys's ACC head corrects in these tests: over random_batch's states (v 5-25,
// s 10-40, r -3..3) every piece acts somewhere: the gap law, the set speed (18 m/s), the closing
// brake and both limits.
AccParams test_acc_law() {
  AccParams p;
  p.T = 1.2;
  p.s0 = 3.0;
  p.k_s = 0.15;
  p.k_v = 0.4;
  p.k_ca_s = 0.2;
  p.k_ca_v = 0.3;
  p.v_set = 18.0;
  p.k_set = 0.4;
  p.a_max = 2.0;
  p.b_max = 4.0;
  return p;
}

// acc: racer-phys's head on the ACC law instead of OVRV.
NetSpec small_spec(bool sees_current, bool increments = false, bool physics = false, bool acc = false) {
  NetSpec s;
  s.layers = 2;
  s.hidden = 5;
  s.seq_len = 4;
  s.dense = 4;
  s.merge = 3;
  s.seq_sees_current = sees_current;
  s.seq_mean = {25, 15, 15, 0.2};
  s.seq_std = {8, 5, 5.5, 1.5};
  s.phy_mean = {15, 25, 0.2};
  s.phy_std = {5, 8, 1.5};
  if (increments) {
    s.seq_sees_current = true;
    s.seq_increments = true;
    // random_batch's rows are independent draws, so their changes are of the rows' own spread.
    s.inc_mean = {0.3, -0.2, 0.1, 0.3};
    s.inc_std = {12, 8, 8, 3};
  }
  if (physics) {  // racer-phys: changes between past rows only
    s.seq_sees_current = false;
    s.seq_increments = true;
    s.inc_mean = {0.3, -0.2, 0.1, 0.3};
    s.inc_std = {12, 8, 8, 3};
    s.physics = acc ? make_acc_physics_head(test_acc_law(), 0.8, {10, 18, -1}, {20, 32, 1})
                    : make_physics_head(0.3, 0.6, 5.0, 1.0, 0.8, {10, 18, -1}, {20, 32, 1});
  }
  return s;
}

// The window layouts: LSTM reads the current row, past rows only, or the changes; and past-only
// under racer-phys's physics head.
struct Layout {
  bool sees_current, increments;
  const char* name;
  bool physics = false;
  bool acc = false;  // the head on the ACC law
};
constexpr Layout kLayouts[] = {{true, false, "sees_current"},
                               {false, false, "past_only"},
                               {true, true, "increments"},
                               {false, false, "physics_head", true},
                               {false, false, "acc_physics_head", true, true}};

NetWeights random_weights(const NetSpec& s, unsigned seed, double scale = 0.8) {
  std::mt19937 rng(seed);
  auto m = [&](Eigen::Index r, Eigen::Index c) { return random_matrix(rng, r, c, -scale, scale); };
  NetWeights w;
  for (int l = 0; l < s.layers; ++l) {
    LstmLayerWeights lw;
    lw.W_ih = m(4 * s.hidden, l == 0 ? NetSpec::kSeqFeatures : s.hidden);
    lw.W_hh = m(4 * s.hidden, s.hidden);
    lw.b = m(4 * s.hidden, 1);
    w.lstm.push_back(lw);
  }
  w.seq_W = m(s.dense, s.hidden);
  w.seq_b = m(s.dense, 1);
  w.phy_W = m(s.dense, 3);
  w.phy_b = m(s.dense, 1);
  w.merge_W = m(s.merge, 2 * s.dense);
  w.merge_b = m(s.merge, 1);
  w.out_W = m(1, s.merge);
  w.out_b = m(1, 1);
  return w;
}

// Physically consistent windows: r = vl - v on every row, phy = (v, s, r) of the last row.
NetBatch random_batch(const NetSpec& s, int B, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> us(10, 40), uv(5, 25), ur(-3, 3), ua(-2, 2);
  const int rows = s.history_length();
  NetBatch b;
  b.seq.resize(B, rows * 4);
  b.phy.resize(B, 3);
  b.target.resize(B);
  b.target_physics.resize(B);
  for (int i = 0; i < B; ++i) {
    for (int k = 0; k < rows; ++k) {
      const double sp = us(rng), v = uv(rng), vl = v + ur(rng);
      b.seq.block(i, k * 4, 1, 4) << sp, v, vl, vl - v;
    }
    const int last = (rows - 1) * 4;
    b.phy.row(i) << b.seq(i, last + 1), b.seq(i, last), b.seq(i, last + 3);
    b.target(i) = ua(rng);
    b.target_physics(i) = ua(rng);
  }
  return b;
}

double sig(double x) { return 1.0 / (1.0 + std::exp(-x)); }

// Independent scalar implementation of models/net_spec.h (loops, no autodiff, no Eigen products).
double reference_predict(const NetSpec& s, const NetWeights& w, const NetBatch& b, int i) {
  const int H = s.hidden, L = s.seq_len;
  std::vector<std::vector<double>> x(static_cast<std::size_t>(L), std::vector<double>(4));
  for (int t = 0; t < L; ++t)
    for (int f = 0; f < 4; ++f) {
      const auto fi = static_cast<std::size_t>(f);
      x[static_cast<std::size_t>(t)][fi] =
          s.seq_increments ? (b.seq(i, (t + 1) * 4 + f) - b.seq(i, t * 4 + f) - s.inc_mean[fi]) / s.inc_std[fi]
                           : (b.seq(i, t * 4 + f) - s.seq_mean[fi]) / s.seq_std[fi];
    }
  for (const auto& lw : w.lstm) {
    std::vector<double> h(static_cast<std::size_t>(H), 0.0), c(static_cast<std::size_t>(H), 0.0);
    std::vector<std::vector<double>> out;
    for (int t = 0; t < L; ++t) {
      const auto& in = x[static_cast<std::size_t>(t)];
      std::vector<double> z(static_cast<std::size_t>(4 * H));
      for (int r = 0; r < 4 * H; ++r) {
        double acc = lw.b(r);
        for (std::size_t k = 0; k < in.size(); ++k) acc += lw.W_ih(r, static_cast<Eigen::Index>(k)) * in[k];
        for (int k = 0; k < H; ++k) acc += lw.W_hh(r, k) * h[static_cast<std::size_t>(k)];
        z[static_cast<std::size_t>(r)] = acc;
      }
      for (int k = 0; k < H; ++k) {
        const auto ki = static_cast<std::size_t>(k);
        const double ig = sig(z[ki]), fg = sig(z[ki + static_cast<std::size_t>(H)]),
                     gg = std::tanh(z[ki + 2 * static_cast<std::size_t>(H)]),
                     og = sig(z[ki + 3 * static_cast<std::size_t>(H)]);
        c[ki] = fg * c[ki] + ig * gg;
        h[ki] = og * std::tanh(c[ki]);
      }
      out.push_back(h);
    }
    x = out;
  }
  const auto& hl = x.back();
  std::vector<double> cat;
  for (int d = 0; d < s.dense; ++d) {
    double acc = w.seq_b(d);
    for (int k = 0; k < H; ++k) acc += w.seq_W(d, k) * hl[static_cast<std::size_t>(k)];
    cat.push_back(std::tanh(acc));
  }
  for (int d = 0; d < s.dense; ++d) {
    double acc = w.phy_b(d);
    for (int k = 0; k < 3; ++k) {
      const auto ki = static_cast<std::size_t>(k);
      acc += w.phy_W(d, k) * (b.phy(i, k) - s.phy_mean[ki]) / s.phy_std[ki];
    }
    cat.push_back(std::tanh(acc));
  }
  double a = w.out_b(0);
  for (int mi = 0; mi < s.merge; ++mi) {
    double acc = w.merge_b(mi);
    for (int k = 0; k < 2 * s.dense; ++k) acc += w.merge_W(mi, k) * cat[static_cast<std::size_t>(k)];
    a += w.out_W(0, mi) * std::tanh(acc);
  }
  if (s.physics && s.physics->law == PhysicsLaw::kAcc) {
    // models/physics_head.h, written out: clamp(min(gap law + B tanh(a / B), set speed, closing
    // brake), -b_max, a_max).
    const PhysicsHead& h = *s.physics;
    const AccParams& p = h.acc;
    const double v = b.phy(i, 0), sp = b.phy(i, 1), r = b.phy(i, 2);
    const double e = sp - p.s0 - p.T * v;
    const double gap = p.k_s * e + p.k_v * r + p.k_ca_s * std::min(e, 0.0) + p.k_ca_v * std::min(r, 0.0);
    const double u = gap + h.bound * std::tanh(a / h.bound);
    const double speed = p.k_set * (p.v_set - v);
    const double brake = r < 0 ? p.a_max - r * r / std::max(sp - p.s0, 0.1) : p.a_max;
    return std::clamp(std::min({u, speed, brake}), -p.b_max, p.a_max);
  }
  if (s.physics) {  // models/physics_head.h, written out: OVRV + B e_v e_s e_r tanh(a / B)
    const PhysicsHead& h = *s.physics;
    const double p[3] = {b.phy(i, 0), b.phy(i, 1), b.phy(i, 2)};
    double e = 1;
    for (int k = 0; k < 3; ++k) {
      const auto ki = static_cast<std::size_t>(k);
      const double out = std::max({h.lo[ki] - p[k], p[k] - h.hi[ki], 0.0});
      if (std::isfinite(h.ramp[ki])) e *= std::max(0.0, 1.0 - out / h.ramp[ki]);
    }
    a = h.k1 * (p[1] - h.eta - h.tau * p[0]) + h.k2 * p[2] + h.bound * e * std::tanh(a / h.bound);
  }
  return a;
}

TEST(NetPredict, MatchesIndependentScalarImplementation) {
  for (const Layout& lay : kLayouts) {
    SCOPED_TRACE(lay.name);
    const NetSpec s = small_spec(lay.sees_current, lay.increments, lay.physics, lay.acc);
    const NetWeights w = random_weights(s, 3);
    const NetBatch b = random_batch(s, 7, 4);
    const Eigen::VectorXd a = net_predict(s, w, b);
    ASSERT_EQ(a.size(), 7);
    for (int i = 0; i < 7; ++i) EXPECT_NEAR(a(i), reference_predict(s, w, b, i), 1e-12) << "window " << i;
  }
}

// One LSTM unit, two steps, one-wide branches; the literal was computed by hand-written scalar
// python (the same formulas, nothing shared with this code base). Step 0 reads
// x = ((20-20)/4, (10-10)/2, (11-10)/2, (1-0)/1) = (0, 0, 0.5, 1) with gates in the order i, f, g, o;
// this pins the gate order, the window layout (oldest row first) and the z-scoring of both inputs.
TEST(NetPredict, HandComputedTinyNet) {
  NetSpec s;
  s.layers = 1;
  s.hidden = 1;
  s.seq_len = 2;
  s.dense = 1;
  s.merge = 1;
  s.seq_mean = {20, 10, 10, 0};
  s.seq_std = {4, 2, 2, 1};
  s.phy_mean = {10, 20, 0};
  s.phy_std = {2, 4, 1};
  NetWeights w;
  LstmLayerWeights lw;
  lw.W_ih.resize(4, 4);
  lw.W_ih << 0.1, 0.2, 0.3, 0.4, -0.2, 0.1, 0.5, 0.3, 0.6, -0.4, 0.2, 0.1, 0.3, 0.3, -0.1, 0.2;
  lw.W_hh.resize(4, 1);
  lw.W_hh << 0.5, -0.5, 0.8, 0.2;
  lw.b = Eigen::VectorXd::Zero(4);
  w.lstm.push_back(lw);
  w.seq_W = Eigen::MatrixXd::Constant(1, 1, 1.5);
  w.seq_b = Eigen::VectorXd::Constant(1, 0.1);
  w.phy_W.resize(1, 3);
  w.phy_W << -0.5, 0.7, 0.9;
  w.phy_b = Eigen::VectorXd::Constant(1, -0.2);
  w.merge_W.resize(1, 2);
  w.merge_W << 0.8, 1.2;
  w.merge_b = Eigen::VectorXd::Constant(1, 0.05);
  w.out_W = Eigen::MatrixXd::Constant(1, 1, 2.0);
  w.out_b = Eigen::VectorXd::Constant(1, -0.3);
  NetBatch b;
  b.seq.resize(1, 8);
  b.seq << 20, 10, 11, 1, 22, 12, 11, -1;  // rows [s, v, vl, r]: (20,10,11,1), (22,12,11,-1)
  b.phy.resize(1, 3);
  b.phy << 12, 22, -1;
  EXPECT_NEAR(net_predict(s, w, b)(0), -1.69703127142104, 1e-12);
}

// d a / d state against central differences of net_predict with the documented state changes.
Eigen::MatrixXd fd_input_derivatives(const NetSpec& s, const NetWeights& w, const NetBatch& b, InputDerivative which) {
  const int rows = s.history_length();
  const int cur = rows - 1;
  // direction j on [s, v, vl, r] rows and on (v, s, r)
  const double seq_dir[3][4] = {{0, 1, 1, 0}, {1, 0, 0, 0}, {0, 0, 1, 1}};
  const double phy_dir[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  const double h = 1e-6;
  Eigen::MatrixXd d(b.seq.rows(), 3);
  for (int j = 0; j < 3; ++j) {
    auto shifted = [&](double eps) {
      NetBatch p = b;
      for (int k = 0; k < 3; ++k) p.phy.col(k).array() += eps * phy_dir[j][k];
      for (int r = 0; r < rows; ++r) {
        const bool moved = which == InputDerivative::kWindow || (which == InputDerivative::kTotal && r == cur);
        if (!moved) continue;
        for (int f = 0; f < 4; ++f) p.seq.col(r * 4 + f).array() += eps * seq_dir[j][f];
      }
      return net_predict(s, w, p);
    };
    d.col(j) = (shifted(h) - shifted(-h)) / (2 * h);
  }
  return d;
}

// racer-phys's ACC head: the tangents are the slopes of whichever piece acts (the gap law plus the
// corrected network, the set speed, the closing brake, the safe speed, a limit), against central differences, over
// enough windows that every piece acts on some.
TEST(NetInputDerivatives, AccHeadsTangentsAreThoseOfThePieceActing) {
  // The tests' law, and one with weak gap gains and a short time gap (as some AstaZero fits have),
  // under which the safe speed, not the gap law, is what binds at the batch's shortest gaps.
  AccParams weak = test_acc_law();
  weak.T = 0.6;
  weak.k_s = 0.02;
  weak.k_ca_s = 0.02;
  weak.k_v = 0.05;
  weak.k_ca_v = 0.0;
  int speed = 0, brake = 0, safe = 0, limit = 0, gap = 0;
  for (const AccParams& law : {test_acc_law(), weak}) {
    NetSpec s = small_spec(false, false, true, true);
    s.physics = make_acc_physics_head(law, 0.8, {10, 18, -1}, {20, 32, 1});
    const AccParams& p = s.physics->acc;
    const NetWeights w = random_weights(s, 7);
    const NetBatch b = random_batch(s, 300, 8);
    const Eigen::MatrixXd d = net_input_derivatives(s, w, b, InputDerivative::kPhy);
    const Eigen::MatrixXd fd = fd_input_derivatives(s, w, b, InputDerivative::kPhy);
    const Eigen::VectorXd a = net_predict(s, w, b);
    for (Eigen::Index i = 0; i < b.phy.rows(); ++i) {
      const double v = b.phy(i, 0), sp = b.phy(i, 1), r = b.phy(i, 2);
      if (a(i) >= p.a_max || a(i) <= -p.b_max) ++limit;
      else if (a(i) == acc_speed_law(p, v)) ++speed;
      else if (r < 0 && a(i) == acc_closing_brake(p.s0, p.a_max, sp, r)) ++brake;
      else if (a(i) == acc_safe_speed_law(p.s0, p.b_max, sp, v, r)) ++safe;
      else ++gap;
      for (int j = 0; j < 3; ++j)
        EXPECT_NEAR(d(i, j), fd(i, j), 1e-6 * (1 + std::abs(fd(i, j)))) << "window " << i << " column " << j;
    }
  }
  EXPECT_GT(speed, 0);
  EXPECT_GT(brake, 0);
  EXPECT_GT(safe, 0);
  EXPECT_GT(limit, 0);
  EXPECT_GT(gap, 0);
}

TEST(NetInputDerivatives, MatchFiniteDifferences) {
  for (const Layout& lay : kLayouts) {
    const bool sees = lay.sees_current;
    const NetSpec s = small_spec(lay.sees_current, lay.increments, lay.physics, lay.acc);
    const NetWeights w = random_weights(s, 5);
    const NetBatch b = random_batch(s, 6, 6);
    for (auto which : {InputDerivative::kPhy, InputDerivative::kTotal, InputDerivative::kWindow}) {
      const Eigen::MatrixXd d = net_input_derivatives(s, w, b, which);
      const Eigen::MatrixXd fd = fd_input_derivatives(s, w, b, which);
      ASSERT_EQ(d.rows(), 6);
      ASSERT_EQ(d.cols(), 3);
      for (int j = 0; j < 3; ++j)
        EXPECT_LE(racer::test::relative_error(d.col(j), fd.col(j)), 1e-6)
            << lay.name << " which " << static_cast<int>(which) << " column " << j;
    }
    // The three derivatives genuinely differ when the LSTM reads the current state...
    const Eigen::MatrixXd phy = net_input_derivatives(s, w, b, InputDerivative::kPhy);
    const Eigen::MatrixXd total = net_input_derivatives(s, w, b, InputDerivative::kTotal);
    const Eigen::MatrixXd win = net_input_derivatives(s, w, b, InputDerivative::kWindow);
    if (!lay.physics) {
      EXPECT_GT((win - total).norm(), 1e-3);
    }
    if (lay.physics) {
      // ...except under racer-phys's layout: changes between past rows only, so the current state,
      // X_phy and a persistent change of state are one derivative.
      EXPECT_EQ((total - phy).norm(), 0.0);
      EXPECT_EQ((win - phy).norm(), 0.0);
    } else if (lay.increments) {
      // ...a change-reading LSTM: the current row alone moves the last change, a persistent
      // change of state moves none, so the window derivative is exactly the X_phy one.
      EXPECT_GT((total - phy).norm(), 1e-3);
      EXPECT_EQ((win - phy).norm(), 0.0);
    } else if (sees) {
      EXPECT_GT((total - phy).norm(), 1e-3);
    } else {
      // ...and the past-only variant's total derivative is exactly the X_phy derivative.
      EXPECT_EQ((total - phy).norm(), 0.0);
    }
  }
}

TEST(NetPredict, PastOnlyIgnoresCurrentRowOfWindow) {
  const NetSpec s = small_spec(false);
  const NetWeights w = random_weights(s, 8);
  NetBatch b = random_batch(s, 4, 9);
  const Eigen::VectorXd a0 = net_predict(s, w, b);
  b.seq.rightCols(4).array() += 3.0;  // row L: the current state, read through X_phy only
  EXPECT_EQ((net_predict(s, w, b) - a0).norm(), 0.0);
  b.seq.col(0).array() += 3.0;  // an older row does matter
  EXPECT_GT((net_predict(s, w, b) - a0).norm(), 1e-6);
}

// Every weight matrix of a NetWeights with a name, for the gradient check.
void for_each_block(NetWeights& w, const std::function<void(const std::string&, Eigen::MatrixXd*, Eigen::VectorXd*)>& f) {
  for (std::size_t l = 0; l < w.lstm.size(); ++l) {
    const std::string p = "lstm[" + std::to_string(l) + "].";
    f(p + "W_ih", &w.lstm[l].W_ih, nullptr);
    f(p + "W_hh", &w.lstm[l].W_hh, nullptr);
    f(p + "b", nullptr, &w.lstm[l].b);
  }
  f("seq_W", &w.seq_W, nullptr);
  f("seq_b", nullptr, &w.seq_b);
  f("phy_W", &w.phy_W, nullptr);
  f("phy_b", nullptr, &w.phy_b);
  f("merge_W", &w.merge_W, nullptr);
  f("merge_b", nullptr, &w.merge_b);
  f("out_W", &w.out_W, nullptr);
  f("out_b", nullptr, &w.out_b);
}

struct GradCase {
  LossKind kind;
  RdcDerivative derivative;
  bool sees_current;
  bool increments = false;
  bool monotone = false;  // racer-m's sign pattern on the X_phy path (models/net_monotone.h)
  bool physics = false;   // racer-phys's physics head (models/physics_head.h)
  double equilibrium = 0;  // racer-phys: the equilibrium anchor's weight (net_loss.h)
  bool acc = false;        // racer-phys's head on the ACC law
  double mse_weight = 1.0; // 0: the penalties alone (racer-s's window batch, trainer.h)
};

std::string case_name(const GradCase& c) {
  const char* k = c.kind == LossKind::kMse ? "mse" : c.kind == LossKind::kPinn ? "pinn" : "racer";
  const char* d = c.derivative == RdcDerivative::kPhy ? "_phy" : c.derivative == RdcDerivative::kTotal ? "_total" : "_window";
  return std::string(k) + d +
         (c.acc ? "_acc_physics_head" : c.physics ? "_physics_head" : c.increments ? "_increments" : c.sees_current ? "_sees_current" : "_past_only") +
         (c.monotone ? "_monotone" : "") + (c.equilibrium > 0 ? "_equilibrium_anchor" : "") +
         (c.mse_weight == 0 ? "_penalties_only" : "");
}

// Readable test names in ctest output instead of a byte dump.
void PrintTo(const GradCase& c, std::ostream* os) { *os << case_name(c); }

class NetLossGradient : public ::testing::TestWithParam<GradCase> {};

TEST_P(NetLossGradient, MatchesCentralDifferencesForEveryWeight) {
  const GradCase c = GetParam();
  NetSpec s = small_spec(c.sees_current, c.increments, c.physics, c.acc);
  if (c.physics && !c.acc) {
    // An envelope around every window of the batch: the gates then pass the whole gradient (with
    // most windows faded, the weights' gradient shrinks to where central differences lose their
    // digits; the gates' share is checked by the input tangents above and the rollout gradient).
    s.physics = make_physics_head(0.3, 0.6, 5.0, 1.0, 2.0, {4, 9, -4}, {26, 41, 4});
  }
  NetWeights w = random_weights(s, 21);
  if (c.monotone) {
    // A stronger history branch, so some window derivatives violate although the X_phy path is
    // rational by construction (where racer-m's penalty acts).
    for (auto& l : w.lstm) l.W_ih *= 3.0;
    w.seq_W *= 3.0;
    sign_initial_weights(w);
  }
  const NetBatch b = random_batch(s, 6, 22);
  LossConfig cfg;
  cfg.kind = c.kind;
  cfg.alpha = 0.6;
  cfg.lambda = {1.3, 0.7, 2.1};
  cfg.derivative = c.derivative;
  cfg.equilibrium_weight = c.equilibrium;
  cfg.mse_weight = c.mse_weight;

  // The check is only meaningful away from the ReLU kinks, and for RACER only if some penalties
  // are active: assert both about this fixed random point.
  const auto which = c.derivative == RdcDerivative::kPhy     ? InputDerivative::kPhy
                     : c.derivative == RdcDerivative::kTotal ? InputDerivative::kTotal
                                                             : InputDerivative::kWindow;
  const Eigen::MatrixXd da = net_input_derivatives(s, w, b, which);
  // (Not for the ACC head: where a limit or the set speed acts, a slope is exactly 0 by design.)
  if (!c.acc) {
    ASSERT_GT(da.cwiseAbs().minCoeff(), 1e-4) << "a derivative sits on a ReLU kink";
  }
  NetWeights g;
  const LossTerms terms = net_loss(s, w, b, cfg, &g);
  if (c.kind == LossKind::kRacer) {
    ASSERT_GT(terms.rdc_v + terms.rdc_s + terms.rdc_r, 1e-3) << "no active penalty: the RDC path is untested";
  }
  if (c.equilibrium > 0) {
    ASSERT_GT(terms.equilibrium, 1e-4) << "a zero anchor term: its gradient path is untested";
  }

  double worst = 0;
  for_each_block(w, [&](const std::string& name, Eigen::MatrixXd* m, Eigen::VectorXd* v) {
    Eigen::MatrixXd analytic;
    {
      NetWeights gg = g;
      for_each_block(gg, [&](const std::string& n2, Eigen::MatrixXd* m2, Eigen::VectorXd* v2) {
        if (n2 == name) analytic = m2 ? *m2 : Eigen::MatrixXd(*v2);
      });
    }
    double* data = m ? m->data() : v->data();
    const Eigen::Index n = m ? m->size() : v->size();
    Eigen::MatrixXd fd(analytic.rows(), analytic.cols());
    for (Eigen::Index k = 0; k < n; ++k) {
      fd.data()[k] = racer::test::central_difference([&] { return net_loss(s, w, b, cfg, nullptr).total; }, data[k], 1e-6);
    }
    const double err = racer::test::relative_error(analytic, fd);
    EXPECT_LE(err, 1e-6) << case_name(c) << ": " << name << " |g| " << analytic.norm() << " |fd| " << fd.norm();
    worst = std::max(worst, err);
  });
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.3g", worst);
  RecordProperty("worst_relative_error", buf);
}

INSTANTIATE_TEST_SUITE_P(
    AllKinds, NetLossGradient,
    ::testing::Values(GradCase{LossKind::kMse, RdcDerivative::kPhy, true}, GradCase{LossKind::kPinn, RdcDerivative::kPhy, true},
                      GradCase{LossKind::kRacer, RdcDerivative::kPhy, true}, GradCase{LossKind::kRacer, RdcDerivative::kTotal, true},
                      GradCase{LossKind::kMse, RdcDerivative::kPhy, false}, GradCase{LossKind::kPinn, RdcDerivative::kPhy, false},
                      GradCase{LossKind::kRacer, RdcDerivative::kPhy, false},
                      GradCase{LossKind::kRacer, RdcDerivative::kTotal, false},
                      GradCase{LossKind::kMse, RdcDerivative::kPhy, true, true},
                      GradCase{LossKind::kRacer, RdcDerivative::kTotal, true, true},
                      // The whole-window derivative: racer-m's penalty (past-only window) and RACER's
                      // --rdc-derivative window. Every LSTM step carries a tangent, so the multi-step
                      // tangent terms (W_hh dh, f dc_prev) reach the weights only here.
                      GradCase{LossKind::kRacer, RdcDerivative::kWindow, false, false, true},
                      // ... and racer-s's window batch: the penalties alone, some active, so the
                      // reverse pass runs (net_loss.cpp gradient_is_zero)
                      GradCase{LossKind::kRacer, RdcDerivative::kWindow, false, false, true, false, 0, false, 0.0},
                      GradCase{LossKind::kRacer, RdcDerivative::kWindow, false},
                      GradCase{LossKind::kRacer, RdcDerivative::kWindow, true},
                      // racer-phys: the physics head on changes between past rows, its data loss
                      GradCase{LossKind::kMse, RdcDerivative::kPhy, false, false, false, true},
                      // ... plus its equilibrium anchor: a second pass of the same weights
                      GradCase{LossKind::kMse, RdcDerivative::kPhy, false, false, false, true, 1.7},
                      // racer-phys on the ACC law, with and without its anchor
                      GradCase{LossKind::kMse, RdcDerivative::kPhy, false, false, false, true, 0, true},
                      GradCase{LossKind::kMse, RdcDerivative::kPhy, false, false, false, true, 1.7, true}),
    [](const ::testing::TestParamInfo<GradCase>& i) { return case_name(i.param); });

TEST(NetLoss, TermsMatchTheirDefinitions) {
  const NetSpec s = small_spec(true);
  const NetWeights w = random_weights(s, 31);
  const NetBatch b = random_batch(s, 9, 32);
  const Eigen::VectorXd a = net_predict(s, w, b);
  const double mse = (a - b.target).squaredNorm() / 9, mse_o = (a - b.target_physics).squaredNorm() / 9;
  for (auto deriv : {RdcDerivative::kPhy, RdcDerivative::kTotal}) {
    const Eigen::MatrixXd d =
        net_input_derivatives(s, w, b, deriv == RdcDerivative::kPhy ? InputDerivative::kPhy : InputDerivative::kTotal);
    const double pv = d.col(0).cwiseMax(0.0).mean(), ps = (-d.col(1)).cwiseMax(0.0).mean(),
                 pr = (-d.col(2)).cwiseMax(0.0).mean();
    LossConfig cfg;
    cfg.derivative = deriv;
    cfg.lambda = {2, 3, 5};
    cfg.alpha = 0.25;
    for (auto kind : {LossKind::kMse, LossKind::kPinn, LossKind::kRacer}) {
      cfg.kind = kind;
      const LossTerms t = net_loss(s, w, b, cfg, nullptr);
      EXPECT_NEAR(t.mse, mse, 1e-12);
      EXPECT_NEAR(t.mse_physics, mse_o, 1e-12);
      EXPECT_NEAR(t.rdc_v, pv, 1e-12);
      EXPECT_NEAR(t.rdc_s, ps, 1e-12);
      EXPECT_NEAR(t.rdc_r, pr, 1e-12);
      const double want = kind == LossKind::kMse    ? mse
                          : kind == LossKind::kPinn ? 0.25 * mse + 0.75 * mse_o
                                                    : mse + 2 * pv + 3 * ps + 5 * pr;
      EXPECT_NEAR(t.total, want, 1e-12);
    }
  }
}

// On the ACC law the equilibrium is s = s0 + T v, and the anchor is the squared correction there,
// B tanh(c / B), taken before the law's arbitration: also where the set speed binds (random_batch's
// speeds reach past test_acc_law's 18 m/s), the prediction then being the speed law whatever c.
TEST(NetLoss, AccHeadsAnchorIsTheSquaredCorrectionAtTheLawsEquilibrium) {
  const NetSpec s = small_spec(false, false, true, true);
  const PhysicsHead& h = *s.physics;
  const NetWeights w = random_weights(s, 43);
  const NetBatch b = random_batch(s, 9, 44);
  const NetBatch eq = equilibrium_batch(s, b);
  NetSpec bare = s;
  bare.physics.reset();
  const Eigen::VectorXd c = net_predict(bare, w, eq);
  double anchor = 0;
  bool above_set_speed = false;
  for (Eigen::Index i = 0; i < 9; ++i) {
    const double v = b.phy(i, 0);
    EXPECT_DOUBLE_EQ(eq.phy(i, 1), h.acc.s0 + h.acc.T * v);
    if (v > h.acc.v_set) above_set_speed = true;
    const double corr = h.bound * std::tanh(c(i) / h.bound);
    anchor += corr * corr / 9;
  }
  ASSERT_TRUE(above_set_speed);
  ASSERT_GT(anchor, 1e-4);
  LossConfig cfg;
  cfg.equilibrium_weight = 1.5;
  EXPECT_NEAR(net_loss(s, w, b, cfg, nullptr).equilibrium, anchor, 1e-12);
}

// racer-phys's equilibrium anchor (net_loss.h): the batch is every window's speed at the physics'
// equilibrium with a steady history, where the physics' own acceleration is 0, so the model's
// prediction there is its correction; the term is the mean squared prediction on that batch and
// enters the total with its weight.
TEST(NetLoss, EquilibriumAnchorIsTheSquaredCorrectionAtThePhysicsEquilibrium) {
  const NetSpec s = small_spec(false, false, true);
  const PhysicsHead& h = *s.physics;
  const NetWeights w = random_weights(s, 41);
  const NetBatch b = random_batch(s, 7, 42);
  const NetBatch eq = equilibrium_batch(s, b);
  ASSERT_EQ(eq.seq.rows(), 7);
  ASSERT_EQ(eq.seq.cols(), b.seq.cols());
  const int F = NetSpec::kSeqFeatures;
  for (Eigen::Index i = 0; i < 7; ++i) {
    const double v = b.phy(i, 0), se = h.eta + h.tau * v;
    EXPECT_EQ(eq.phy(i, 0), v);
    EXPECT_DOUBLE_EQ(eq.phy(i, 1), se);
    EXPECT_EQ(eq.phy(i, 2), 0.0);
    EXPECT_NEAR(physics_acceleration(h, eq.phy(i, 0), eq.phy(i, 1), eq.phy(i, 2)), 0.0, 1e-12);
    for (Eigen::Index k = 0; k < eq.seq.cols() / F; ++k) {  // every row the same state [s, v, vl = v, r = 0]
      EXPECT_DOUBLE_EQ(eq.seq(i, k * F + 0), se);
      EXPECT_EQ(eq.seq(i, k * F + 1), v);
      EXPECT_EQ(eq.seq(i, k * F + 2), v);
      EXPECT_EQ(eq.seq(i, k * F + 3), 0.0);
    }
  }
  const Eigen::VectorXd c = net_predict(s, w, eq);
  const double anchor = c.squaredNorm() / 7;
  ASSERT_GT(anchor, 1e-4);
  const double mse = (net_predict(s, w, b) - b.target).squaredNorm() / 7;
  LossConfig cfg;
  const LossTerms off = net_loss(s, w, b, cfg, nullptr);
  EXPECT_EQ(off.equilibrium, 0.0);
  EXPECT_NEAR(off.total, mse, 1e-12);
  cfg.equilibrium_weight = 2.5;
  const LossTerms on = net_loss(s, w, b, cfg, nullptr);
  EXPECT_NEAR(on.equilibrium, anchor, 1e-12);
  EXPECT_NEAR(on.mse, mse, 1e-12);
  EXPECT_NEAR(on.total, mse + 2.5 * anchor, 1e-12);
  // Training runs in float: the same term there, to float's precision.
  cfg.precision = Precision::kFloat;
  const LossTerms on_float = net_loss(s, w, b, cfg, nullptr);
  EXPECT_NEAR(on_float.equilibrium, anchor, 1e-5 * (1 + anchor));
  EXPECT_NEAR(on_float.total, mse + 2.5 * anchor, 1e-5 * (1 + on.total));
  cfg.precision = Precision::kDouble;
  // A net without a physics head has no equilibrium to anchor to.
  EXPECT_THROW(equilibrium_batch(small_spec(false), b), std::invalid_argument);
  const NetSpec plain = small_spec(false);
  const NetWeights wp = random_weights(plain, 41);
  EXPECT_EQ(net_loss(plain, wp, random_batch(plain, 7, 42), cfg, nullptr).equilibrium, 0.0);
}

TEST(NetLoss, PenaltiesAloneWithEveryDerivativeRightHaveAZeroGradientAsCentralDifferencesSay) {
  // racer-s's window batch (the penalties alone) where no penalty acts: net_loss skips the reverse
  // pass and must still give the true gradient, 0, which the loss's flatness around the point
  // confirms weight by weight. With a weak history branch the window derivative is the monotone
  // X_phy path's, rational by construction.
  const NetSpec s = small_spec(false);
  NetWeights w = random_weights(s, 21);
  for (auto& l : w.lstm) l.W_ih *= 0.01;
  w.seq_W *= 0.01;
  sign_initial_weights(w);
  const NetBatch b = random_batch(s, 6, 22);
  LossConfig cfg;
  cfg.kind = LossKind::kRacer;
  cfg.derivative = RdcDerivative::kWindow;
  cfg.lambda = {1.3, 0.7, 2.1};
  cfg.mse_weight = 0.0;
  const Eigen::MatrixXd da = net_input_derivatives(s, w, b, InputDerivative::kWindow);
  ASSERT_LT(da.col(0).maxCoeff(), -1e-4);  // (B x 3: da/dv, da/ds, da/dr; away from the kinks)
  ASSERT_GT(da.col(1).minCoeff(), 1e-4);
  ASSERT_GT(da.col(2).minCoeff(), 1e-4);
  NetWeights g;
  const LossTerms terms = net_loss(s, w, b, cfg, &g);
  EXPECT_EQ(terms.total, 0.0);
  for_each_block(w, [&](const std::string& name, Eigen::MatrixXd* m, Eigen::VectorXd* v) {
    double* data = m ? m->data() : v->data();
    const Eigen::Index n = m ? m->size() : v->size();
    for (Eigen::Index k = 0; k < n; ++k) {
      EXPECT_EQ(racer::test::central_difference([&] { return net_loss(s, w, b, cfg, nullptr).total; }, data[k], 1e-6), 0.0)
          << name << "[" << k << "]";
    }
  });
  for_each_block(g, [&](const std::string& name, Eigen::MatrixXd* m, Eigen::VectorXd* v) {
    EXPECT_EQ(m ? m->cwiseAbs().maxCoeff() : v->cwiseAbs().maxCoeff(), 0.0) << name;
    EXPECT_EQ(m ? m->size() : v->size(), [&] {
      Eigen::Index n = 0;
      for_each_block(w, [&](const std::string& n2, Eigen::MatrixXd* m2, Eigen::VectorXd* v2) {
        if (n2 == name) n = m2 ? m2->size() : v2->size();
      });
      return n;
    }()) << name << ": the zero gradient has the weights' shape";
  });
}

TEST(NetLoss, RacerGradientDiffersFromMseGradient) {
  // The penalty's second-order path must reach the weights (incl. the LSTM for kTotal).
  const NetSpec s = small_spec(true);
  const NetWeights w = random_weights(s, 21);
  const NetBatch b = random_batch(s, 6, 22);
  LossConfig mse_cfg, racer_cfg;
  racer_cfg.kind = LossKind::kRacer;
  racer_cfg.derivative = RdcDerivative::kTotal;
  NetWeights g0, g1;
  net_loss(s, w, b, mse_cfg, &g0);
  net_loss(s, w, b, racer_cfg, &g1);
  EXPECT_GT((g1.phy_W - g0.phy_W).norm(), 1e-6);
  EXPECT_GT((g1.lstm[0].W_ih - g0.lstm[0].W_ih).norm(), 1e-6);
}

TEST(NetLoss, BadShapesThrow) {
  const NetSpec s = small_spec(true);
  NetWeights w = random_weights(s, 1);
  NetBatch b = random_batch(s, 3, 2);
  LossConfig cfg;
  cfg.kind = LossKind::kPinn;
  NetBatch no_ovrv = b;
  no_ovrv.target_physics.resize(0);
  EXPECT_THROW(net_loss(s, w, no_ovrv, cfg, nullptr), std::invalid_argument);
  NetBatch short_seq = b;
  short_seq.seq.conservativeResize(3, 12);
  EXPECT_THROW(net_predict(s, w, short_seq), std::invalid_argument);
  NetWeights bad = w;
  bad.merge_W.resize(3, 7);
  EXPECT_THROW(net_predict(s, bad, b), std::invalid_argument);
  NetSpec zero_std = s;
  zero_std.phy_std[1] = 0;
  EXPECT_THROW(net_predict(zero_std, w, b), std::invalid_argument);
  NetBatch empty;
  EXPECT_THROW(net_predict(s, w, empty), std::invalid_argument);
}

}  // namespace
}  // namespace racer

namespace racer {
namespace {

// Training may run in float: same losses and gradients as double to float accuracy.
TEST(NetLoss, FloatPrecisionAgreesWithDouble) {
  const NetSpec s = small_spec(true);
  const NetWeights w = random_weights(s, 41);
  const NetBatch b = random_batch(s, 16, 42);
  for (auto kind : {LossKind::kMse, LossKind::kPinn, LossKind::kRacer})
    for (auto deriv : {RdcDerivative::kPhy, RdcDerivative::kTotal}) {
      LossConfig cfg;
      cfg.kind = kind;
      cfg.derivative = deriv;
      NetWeights gd, gf;
      const LossTerms td = net_loss(s, w, b, cfg, &gd);
      cfg.precision = Precision::kFloat;
      const LossTerms tf = net_loss(s, w, b, cfg, &gf);
      EXPECT_NEAR(tf.total, td.total, 1e-5 * std::max(1.0, std::abs(td.total)));
      EXPECT_NEAR(tf.rdc_v + tf.rdc_s + tf.rdc_r, td.rdc_v + td.rdc_s + td.rdc_r, 1e-5);
      EXPECT_LE((gf.lstm[0].W_hh - gd.lstm[0].W_hh).norm(), 1e-4 * gd.lstm[0].W_hh.norm());
      EXPECT_LE((gf.phy_W - gd.phy_W).norm(), 1e-4 * gd.phy_W.norm());
      EXPECT_LE((gf.out_W - gd.out_W).norm(), 1e-4 * gd.out_W.norm());
    }
}

}  // namespace
}  // namespace racer

namespace racer {
namespace {

// net_predict and net_input_derivatives record the graph in chunks of windows (to bound memory on
// long files); every window must come out as if evaluated on its own, across chunk boundaries.
TEST(NetPredict, ChunkedLongBatchEqualsWindowByWindow) {
  const NetSpec s = small_spec(true);
  const NetWeights w = random_weights(s, 51);
  const NetBatch b = random_batch(s, 600, 52);
  const Eigen::VectorXd a = net_predict(s, w, b);
  const Eigen::MatrixXd d = net_input_derivatives(s, w, b, InputDerivative::kWindow);
  ASSERT_EQ(a.size(), 600);
  ASSERT_EQ(d.rows(), 600);
  for (int i : {0, 1, 39, 40, 41, 255, 256, 257, 511, 512, 599}) {
    NetBatch one;
    one.seq = b.seq.row(i);
    one.phy = b.phy.row(i);
    EXPECT_NEAR(a(i), net_predict(s, w, one)(0), 1e-12) << "window " << i;
    const Eigen::MatrixXd di = net_input_derivatives(s, w, one, InputDerivative::kWindow);
    EXPECT_LE((d.row(i) - di.row(0)).norm(), 1e-12 * (1 + di.norm())) << "window " << i;
  }
}

}  // namespace
}  // namespace racer
