#include "certify/sym_interval.h"

#include <algorithm>
#include <cfloat>
#include <cmath>

namespace racer::iv {
namespace {

// Rounding margins as in interval.cpp: a factor-2 safety over the error bounds of each step.
constexpr double kEps = DBL_EPSILON;
constexpr double kTiny = 1e-300;

// sum_j |G_kj|, rounded up (the sum of m non-negative terms errs by at most m u of itself).
Eigen::VectorXd row_abs(const Eigen::MatrixXd& G) {
  const double grow = 1 + (static_cast<double>(G.cols()) + 2) * 2 * kEps;
  return (G.cwiseAbs().rowwise().sum() * grow).array() + kTiny;
}

}  // namespace

Interval SymVec::concretize(Eigen::Index k) const {
  const double grow = 1 + (static_cast<double>(G.cols()) + 4) * 2 * kEps;
  const double rad = (G.row(k).cwiseAbs().sum() + e(k)) * grow + kTiny;
  return {down(c(k) - rad, 2 * kEps, kTiny), up(c(k) + rad, 2 * kEps, kTiny)};
}

void SymVec::tighten(Eigen::Index k, Interval x) {
  const Interval mine = concretize(k);
  if (x.hi - x.lo >= mine.hi - mine.lo) return;
  const double mid = 0.5 * (x.lo + x.hi);
  c(k) = mid;
  G.row(k).setZero();
  e(k) = up(std::max(x.hi - mid, mid - x.lo), 4 * kEps, kTiny);
}

void SymVec::pad(Eigen::Index m) {
  if (G.cols() >= m) return;
  const Eigen::Index old = G.cols();
  G.conservativeResize(Eigen::NoChange, m);
  G.rightCols(m - old).setZero();
}

Eigen::Index SymVec::consolidate(Eigen::Index m) {
  pad(m);
  const Eigen::Index n = size();
  G.conservativeResize(Eigen::NoChange, m + n);
  G.rightCols(n) = e.asDiagonal();
  e.setZero();
  return m + n;
}

SymVec sym_stack(const SymVec& a, const SymVec& b) {
  SymVec s;
  s.c.resize(a.size() + b.size());
  s.c << a.c, b.c;
  s.G.resize(a.size() + b.size(), a.G.cols());
  s.G << a.G, b.G;
  s.e.resize(a.size() + b.size());
  s.e << a.e, b.e;
  return s;
}

SymVec sym_rows(const SymVec& a, Eigen::Index start, Eigen::Index n) {
  return {a.c.segment(start, n), a.G.middleRows(start, n), a.e.segment(start, n)};
}

SymVec sym_linear(const Eigen::MatrixXd& W, const SymVec& x, const Eigen::VectorXd& b) {
  const Eigen::MatrixXd aW = W.cwiseAbs();
  SymVec y;
  y.c = W * x.c + b;
  y.G = W * x.G;
  // Rounding: each of the n-term dot products errs by <= n u sum|terms|; 2x margin and the adds.
  const double rel = (static_cast<double>(W.cols()) + 4) * 2 * kEps;
  const Eigen::VectorXd mag = aW * (x.c.cwiseAbs() + row_abs(x.G)) + b.cwiseAbs();
  y.e = ((aW * x.e) * (1 + rel) + rel * mag).array() + static_cast<double>(W.cols() + 4) * kTiny;
  return y;
}

SymVec sym_add(const SymVec& x, const SymVec& y) {
  SymVec s;
  s.c = x.c + y.c;
  s.G = x.G + y.G;
  s.e = ((x.e + y.e) * (1 + 4 * kEps) + 4 * kEps * (s.c.cwiseAbs() + row_abs(s.G))).array() + kTiny;
  return s;
}

SymVec sym_mul(const SymVec& x, const SymVec& y) {
  // (cx + X)(cy + Y) = cx cy + cx Y_lin + cy X_lin + remainder, with |X Y| <= rx ry.
  SymVec s;
  s.c = x.c.cwiseProduct(y.c);
  s.G = x.c.asDiagonal() * y.G;
  s.G += y.c.asDiagonal() * x.G;
  const Eigen::VectorXd rx = row_abs(x.G) + x.e, ry = row_abs(y.G) + y.e;
  const Eigen::VectorXd rem = x.c.cwiseAbs().cwiseProduct(y.e) + y.c.cwiseAbs().cwiseProduct(x.e) + rx.cwiseProduct(ry);
  const Eigen::VectorXd mag =
      s.c.cwiseAbs() + x.c.cwiseAbs().cwiseProduct(row_abs(y.G)) + y.c.cwiseAbs().cwiseProduct(row_abs(x.G));
  s.e = (rem * (1 + 8 * kEps) + 8 * kEps * mag).array() + 4 * kTiny;
  return s;
}

SymVec sym_activation(const SymVec& x, Activation f) {
  const Eigen::Index n = x.size();
  Eigen::VectorXd lambda(n), mu(n), rad(n);
  for (Eigen::Index k = 0; k < n; ++k) {
    const Interval r = x.concretize(k);
    const Interval L{r.lo, r.lo}, U{r.hi, r.hi};
    // f' is unimodal with its peak at 0, so its minimum over [lo, hi] is at an endpoint; a slope
    // below it (the lower enclosures, then a margin) makes f(x) - slope x non-decreasing on [lo, hi].
    const Interval dl = f == Activation::kTanh ? dtanh(L) : dsigmoid(L);
    const Interval du = f == Activation::kTanh ? dtanh(U) : dsigmoid(U);
    const double slope = std::max(0.0, std::min(dl.lo, du.lo) * (1 - 64 * kEps));
    const Interval fl = f == Activation::kTanh ? tanh(L) : sigmoid(L);
    const Interval fu = f == Activation::kTanh ? tanh(U) : sigmoid(U);
    const double g_lo = add(fl, mul(-slope, L)).lo, g_hi = add(fu, mul(-slope, U)).hi;
    lambda(k) = slope;
    mu(k) = 0.5 * (g_lo + g_hi);
    rad(k) = up(std::max(g_hi - mu(k), mu(k) - g_lo), 4 * kEps, kTiny);
  }
  // y = slope x + g, g in [mu - rad, mu + rad].
  SymVec y;
  y.c = lambda.cwiseProduct(x.c) + mu;
  y.G = lambda.asDiagonal() * x.G;
  const Eigen::VectorXd mag = lambda.cwiseProduct(x.c.cwiseAbs() + row_abs(x.G)) + mu.cwiseAbs();
  y.e = ((lambda.cwiseProduct(x.e) + rad) * (1 + 4 * kEps) + 4 * kEps * mag).array() + 2 * kTiny;
  return y;
}

}  // namespace racer::iv
