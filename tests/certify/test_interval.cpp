// Interval ops are enclosures: at random points inside the input intervals the exact operation's
// value (computed in double, so up to an ulp, which the widening covers) lies inside the output.
#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "certify/interval.h"
#include "certify/sym_interval.h"

namespace racer {
namespace {

using iv::Interval;

struct Rand {
  std::mt19937_64 rng{42};
  double u(double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng); }
  // Intervals of all sign patterns and widths, including points and ones touching 0.
  Interval interval(double scale) {
    const int kind = static_cast<int>(u(0, 6));
    const double a = u(-scale, scale), w = std::fabs(u(0, scale));
    switch (kind) {
      case 0: return {a, a};
      case 1: return {0, w};
      case 2: return {-w, 0};
      default: return {a, a + w};
    }
  }
  double inside(Interval x) { return x.lo == x.hi ? x.lo : u(x.lo, x.hi); }
};

double sig(double x) { return 1.0 / (1.0 + std::exp(-x)); }

TEST(Interval, ScalarOpsEncloseTheirPointValues) {
  Rand r;
  for (int trial = 0; trial < 2000; ++trial) {
    const double scale = std::pow(10.0, r.u(-3, 2));
    const Interval a = r.interval(scale), b = r.interval(scale);
    const Interval m = iv::mul(a, b), s = iv::add(a, b), t = iv::tanh(a), g = iv::sigmoid(a), dt = iv::dtanh(a),
                   dg = iv::dsigmoid(a);
    for (int k = 0; k < 20; ++k) {
      const double x = k == 0 ? a.lo : k == 1 ? a.hi : r.inside(a), y = r.inside(b);
      EXPECT_TRUE(m.contains(x * y)) << "[" << a.lo << "," << a.hi << "]*[" << b.lo << "," << b.hi << "] at " << x
                                     << "*" << y << " -> [" << m.lo << "," << m.hi << "]";
      EXPECT_TRUE(s.contains(x + y));
      EXPECT_TRUE(t.contains(std::tanh(x)));
      EXPECT_TRUE(g.contains(sig(x)));
      EXPECT_TRUE(dt.contains(1.0 / (std::cosh(x) * std::cosh(x)))) << x;
      EXPECT_TRUE(dg.contains(sig(x) * sig(-x))) << x;  // not 1 - sig(x): it cancels for large x
    }
    // Derivative ranges are tight at their extremes: the peak is reached when 0 is inside.
    if (a.lo <= 0 && a.hi >= 0) {
      EXPECT_EQ(dt.hi, 1.0);
      EXPECT_EQ(dg.hi, 0.25);
    }
  }
}

TEST(Interval, SignsFixedByTheFactorsSurviveTheWidening) {
  EXPECT_EQ(iv::mul(Interval{0.5, 2}, Interval{-3, 0}).hi, 0.0);
  EXPECT_EQ(iv::mul(Interval{-2, -0.5}, Interval{-3, 0}).lo, 0.0);
  EXPECT_EQ(iv::mul(Interval{0, 0}, Interval{-3, 5}).lo, 0.0);
  EXPECT_EQ(iv::mul(Interval{0, 0}, Interval{-3, 5}).hi, 0.0);
  EXPECT_GE(iv::dtanh(Interval{30, 800}).lo, 0.0);
  // A non-negative matrix times a non-positive vector: hi exactly <= 0 despite the rounding margin.
  Eigen::MatrixXd W(2, 3);
  W << 0.3, 0.0, 1.7, 0.1, 0.2, 0.0;
  iv::IMat x, out;
  x.resize(3, 1);
  x.lo << -1, -2, -0.5;
  x.hi << 0, -1e-3, 0;
  iv::MatMul mm;
  mm(W, W.cwiseAbs(), x, nullptr, out);
  EXPECT_LE(out.hi(0, 0), 0.0);
  EXPECT_LE(out.hi(1, 0), 0.0);
  // ... but a positive term keeps a positive upper end.
  x.hi(0, 0) = 1e-300;
  mm(W, W.cwiseAbs(), x, nullptr, out);
  EXPECT_GT(out.hi(0, 0), 0.0);
}

TEST(Interval, MatrixProductsEncloseTheirPointValues) {
  Rand r;
  iv::MatMul mm;
  for (int trial = 0; trial < 200; ++trial) {
    const int rows = 1 + static_cast<int>(r.u(0, 12)), cols = 1 + static_cast<int>(r.u(0, 40)), K = 3;
    Eigen::MatrixXd W(rows, cols);
    for (int i = 0; i < rows; ++i)
      for (int j = 0; j < cols; ++j) W(i, j) = r.u(0, 1) < 0.2 ? 0.0 : r.u(-2, 2);
    Eigen::VectorXd b(rows);
    for (int i = 0; i < rows; ++i) b(i) = r.u(-1, 1);
    iv::IMat x, out;
    x.resize(cols, K);
    std::vector<Interval> xs(static_cast<std::size_t>(cols));
    for (int j = 0; j < cols; ++j)
      for (int k = 0; k < K; ++k) {
        const Interval a = r.interval(std::pow(10.0, r.u(-2, 1)));
        x.lo(j, k) = a.lo;
        x.hi(j, k) = a.hi;
        if (k == 0) xs[static_cast<std::size_t>(j)] = a;
      }
    mm(W, W.cwiseAbs(), x, &b, out);
    std::vector<Interval> scalar(static_cast<std::size_t>(rows));
    iv::matvec(W, xs.data(), &b, scalar.data());
    for (int s = 0; s < 30; ++s) {
      Eigen::MatrixXd p(cols, K);
      for (int j = 0; j < cols; ++j)
        for (int k = 0; k < K; ++k) p(j, k) = r.inside({x.lo(j, k), x.hi(j, k)});
      Eigen::MatrixXd y = W * p;
      y.col(0) += b;
      for (int i = 0; i < rows; ++i) {
        for (int k = 0; k < K; ++k) {
          EXPECT_LE(out.lo(i, k), y(i, k));
          EXPECT_GE(out.hi(i, k), y(i, k));
        }
        EXPECT_TRUE(scalar[static_cast<std::size_t>(i)].contains(y(i, 0)));
      }
    }
  }
}

TEST(Interval, UnboundedInputsGiveUnboundedRowsOnly) {
  Eigen::MatrixXd W(2, 2);
  W << 1.0, 0.0, 0.0, -2.0;
  const Interval x[2] = {{-INFINITY, INFINITY}, {1, 2}};
  Interval out[2];
  iv::matvec(W, x, nullptr, out);
  EXPECT_EQ(out[0].lo, -INFINITY);
  EXPECT_EQ(out[0].hi, INFINITY);
  EXPECT_TRUE(out[1].contains(-4) && out[1].contains(-2));
  EXPECT_LT(out[1].hi, -1.99);
  const Interval g = iv::sigmoid(out[0]);
  EXPECT_EQ(g.lo, 0.0);
  EXPECT_EQ(g.hi, 1.0);
}

// Infinite bounds are handled, not absorbed: a NaN from 0 * inf or from the midpoint of
// [-inf, inf] used to pass only because std::max(0.0, NaN) happens to return 0.0.
TEST(Interval, ProductsWithInfiniteBoundsAreExactNeverNaN) {
  const auto same = [](Interval a, Interval b) { return a.lo == b.lo && a.hi == b.hi; };
  const Interval all{-INFINITY, INFINITY};
  EXPECT_TRUE(same(iv::mul(Interval{0, 1}, all), all));
  EXPECT_TRUE(same(iv::mul(all, Interval{-1, 0}), all));
  EXPECT_TRUE(same(iv::mul(Interval{0, 2}, Interval{1, INFINITY}), Interval{0, INFINITY}));
  EXPECT_TRUE(same(iv::mul(Interval{-1, 0}, Interval{1, INFINITY}), Interval{-INFINITY, 0}));
  EXPECT_TRUE(same(iv::mul(Interval{0, 0}, all), Interval{0, 0}));
  const Interval neg = iv::mul(Interval{0.5, 1}, Interval{-INFINITY, -1});
  EXPECT_EQ(neg.lo, -INFINITY);
  EXPECT_TRUE(neg.contains(-0.5) && neg.hi < -0.49 && neg.hi <= 0);

  // The matrix product: column 0 of x is (x0, x1, x2) = ((-inf, inf), [0.2, 0.3], [-1, 1]) with
  // the bias, column 1 (a tangent, no bias) is ([1, inf), 2, 1). Only rows that give an unbounded
  // entry a non-zero weight become unbounded; the others keep tight finite bounds.
  Eigen::MatrixXd W(4, 3);
  W << 1.0, 0.5, 0.0,  //
      0.0, 2.0, -1.0,  //
      0.0, 0.0, 3.0,   //
      0.0, -1.5, 0.0;
  const Eigen::VectorXd b = Eigen::Vector4d(0.1, -0.2, 0.3, 0.0);
  iv::IMat x, out;
  x.resize(3, 2);
  x.lo << -INFINITY, 1, 0.2, 2, -1, 1;
  x.hi << INFINITY, INFINITY, 0.3, 2, 1, 1;
  iv::MatMul mm;
  mm(W, W.cwiseAbs(), x, &b, out);
  EXPECT_FALSE(out.lo.array().isNaN().any()) << out.lo;
  EXPECT_FALSE(out.hi.array().isNaN().any()) << out.hi;
  EXPECT_EQ(out.lo(0, 0), -INFINITY);
  EXPECT_EQ(out.hi(0, 0), INFINITY);
  const Interval r1{2 * 0.2 - 1 - 0.2, 2 * 0.3 + 1 - 0.2}, r2{-3 + 0.3, 3 + 0.3}, r3{-1.5 * 0.3, -1.5 * 0.2};
  for (const auto& [row, want] : {std::pair{1, r1}, std::pair{2, r2}, std::pair{3, r3}}) {
    EXPECT_LE(out.lo(row, 0), want.lo) << row;
    EXPECT_GE(out.hi(row, 0), want.hi) << row;
    EXPECT_GT(out.lo(row, 0), want.lo - 1e-12) << row;  // tight: the rounding margin only
    EXPECT_LT(out.hi(row, 0), want.hi + 1e-12) << row;
  }
  EXPECT_LE(out.lo(0, 1), 2.0);
  EXPECT_GT(out.lo(0, 1), 2.0 - 1e-12);
  EXPECT_EQ(out.hi(0, 1), INFINITY);
  for (const auto& [row, want] : {std::pair{1, 3.0}, std::pair{2, 3.0}, std::pair{3, -3.0}}) {
    EXPECT_TRUE((Interval{out.lo(row, 1), out.hi(row, 1)}.contains(want))) << row;
    EXPECT_LT(out.hi(row, 1) - out.lo(row, 1), 1e-12) << row;
  }
  // The endpoint form agrees with the scalar matvec on the unbounded column.
  std::vector<Interval> col{{-INFINITY, INFINITY}, {0.2, 0.3}, {-1, 1}}, ref(4);
  iv::matvec(W, col.data(), &b, ref.data());
  for (int i = 0; i < 4; ++i) {
    EXPECT_EQ(out.lo(i, 0), ref[static_cast<std::size_t>(i)].lo) << i;
    EXPECT_EQ(out.hi(i, 0), ref[static_cast<std::size_t>(i)].hi) << i;
  }
}

}  // namespace
}  // namespace racer

namespace racer {
namespace {

// Symbolic intervals enclose: at random symbol values and remainders, the point computation of
// each op applied to the forms' point values lies inside the result's concretisation.
TEST(SymInterval, OpsEncloseTheirPointValues) {
  std::mt19937_64 rng(7);
  auto u = [&](double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng); };
  const Eigen::Index n = 6, m = 5;
  auto random_form = [&](double scale) {
    iv::SymVec x{Eigen::VectorXd(n), Eigen::MatrixXd(n, m), Eigen::VectorXd(n)};
    for (Eigen::Index k = 0; k < n; ++k) {
      x.c(k) = u(-scale, scale);
      x.e(k) = u(0, 0.1 * scale);
      for (Eigen::Index j = 0; j < m; ++j) x.G(k, j) = u(-0.5, 0.5) * scale;
    }
    return x;
  };
  Eigen::MatrixXd W(4, n);
  for (Eigen::Index i = 0; i < W.rows(); ++i)
    for (Eigen::Index j = 0; j < n; ++j) W(i, j) = u(-1, 1);
  const Eigen::VectorXd b = Eigen::VectorXd::Constant(4, 0.3);
  for (int trial = 0; trial < 200; ++trial) {
    const double scale = std::pow(10.0, u(-2, 1));
    const iv::SymVec x = random_form(scale), y = random_form(scale);
    const iv::SymVec lin = iv::sym_linear(W, x, b), sum = iv::sym_add(x, y), prod = iv::sym_mul(x, y),
                     th = iv::sym_activation(x, iv::Activation::kTanh),
                     sg = iv::sym_activation(x, iv::Activation::kSigmoid);
    iv::SymVec cons = x;
    cons.consolidate(m);
    for (int s = 0; s < 50; ++s) {
      Eigen::VectorXd eps(m);
      for (Eigen::Index j = 0; j < m; ++j) eps(j) = u(-1, 1);
      Eigen::VectorXd px(n), py(n);
      for (Eigen::Index k = 0; k < n; ++k) {
        px(k) = x.c(k) + x.G.row(k).dot(eps) + u(-1, 1) * x.e(k);
        py(k) = y.c(k) + y.G.row(k).dot(eps) + u(-1, 1) * y.e(k);
      }
      const Eigen::VectorXd pl = W * px + b;
      for (Eigen::Index k = 0; k < 4; ++k) EXPECT_TRUE(lin.concretize(k).contains(pl(k)));
      for (Eigen::Index k = 0; k < n; ++k) {
        EXPECT_TRUE(sum.concretize(k).contains(px(k) + py(k)));
        EXPECT_TRUE(prod.concretize(k).contains(px(k) * py(k)));
        EXPECT_TRUE(th.concretize(k).contains(std::tanh(px(k))));
        EXPECT_TRUE(sg.concretize(k).contains(sig(px(k))));
        EXPECT_TRUE(cons.concretize(k).contains(px(k)));
      }
    }
  }
}

}  // namespace
}  // namespace racer
