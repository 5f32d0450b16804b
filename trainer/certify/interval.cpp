#include "certify/interval.h"

#include <algorithm>
#include <cfloat>
#include <cmath>
#include <vector>

namespace racer::iv {
namespace {

// One rounding of + - * / is within u = DBL_EPSILON / 2 relative of the exact result; kRel covers
// the two or three roundings of a step with a factor-2 margin. kTiny covers underflow of a product
// (at most 2^-1074 absolute per product) by a wide margin and is far below any derivative a
// certificate reports. libm's tanh/exp/cosh are within a few ulp (glibc documents <= 2-3 ulp),
// kFnRel allows 16 ulp.
constexpr double kRel = 4 * DBL_EPSILON;
constexpr double kFnRel = 16 * DBL_EPSILON;
constexpr double kTiny = 1e-300;

double tanh_val(double x) { return std::tanh(x); }
double sig_val(double x) { return 1.0 / (1.0 + std::exp(-x)); }
// tanh'(x) = sech^2(x) and sig'(x) = sech^2(x / 2) / 4, in the cosh form that keeps relative
// accuracy in the tails (1 - tanh^2 cancels there); cosh overflowing to inf gives the limit 0.
double dtanh_val(double x) {
  const double c = std::cosh(x);
  return 1.0 / (c * c);
}
double dsig_val(double x) {
  const double c = std::cosh(0.5 * x);
  return 0.25 / (c * c);
}

// The derivative of an even, unimodal bump over [lo, hi]: largest at the point nearest 0, smallest
// at the endpoint farthest from 0.
Interval bump(double lo, double hi, double (*f)(double), double peak) {
  const double near = (lo <= 0 && hi >= 0) ? 0.0 : std::min(std::fabs(lo), std::fabs(hi));
  const double far = std::max(std::fabs(lo), std::fabs(hi));
  const double top = near == 0.0 ? peak : std::min(peak, up(f(near), kFnRel, kTiny));
  return {std::max(0.0, down(f(far), kFnRel, kTiny)), top};
}

}  // namespace

double down(double x, double rel, double abs) { return std::isfinite(x) ? x - std::fabs(x) * rel - abs : x; }
double up(double x, double rel, double abs) { return std::isfinite(x) ? x + std::fabs(x) * rel + abs : x; }

// A sum has no underflow error (a tiny sum is exact), so relative widening suffices and keeps signs.
Interval add(Interval a, Interval b) { return {down(a.lo + b.lo, kRel, 0), up(a.hi + b.hi, kRel, 0)}; }

// A corner product of an enclosure: an endpoint 0 times an infinite endpoint is 0, not NaN (every
// element of an interval is a finite real, and 0 times any of them is 0; the unbounded side comes
// from the other corners).
namespace {
double corner(double x, double y) { return x == 0 || y == 0 ? 0.0 : x * y; }
}  // namespace

Interval mul(Interval a, Interval b) {
  const bool zero = (a.lo == 0 && a.hi == 0) || (b.lo == 0 && b.hi == 0);
  if (zero) return {0, 0};
  const double p1 = corner(a.lo, b.lo), p2 = corner(a.lo, b.hi), p3 = corner(a.hi, b.lo), p4 = corner(a.hi, b.hi);
  double lo = down(std::min(std::min(p1, p2), std::min(p3, p4)), kRel, kTiny);
  double hi = up(std::max(std::max(p1, p2), std::max(p3, p4)), kRel, kTiny);
  // Signs the factors fix exactly survive the widening.
  if ((a.lo >= 0 && b.lo >= 0) || (a.hi <= 0 && b.hi <= 0)) lo = std::max(lo, 0.0);
  if ((a.lo >= 0 && b.hi <= 0) || (a.hi <= 0 && b.lo >= 0)) hi = std::min(hi, 0.0);
  return {lo, hi};
}

Interval mul(double w, Interval a) { return mul(Interval{w, w}, a); }

Interval intersect(Interval a, Interval b) { return {std::max(a.lo, b.lo), std::min(a.hi, b.hi)}; }

Interval tanh(Interval a) {
  return {std::max(-1.0, down(tanh_val(a.lo), kFnRel, kTiny)), std::min(1.0, up(tanh_val(a.hi), kFnRel, kTiny))};
}
Interval sigmoid(Interval a) {
  return {std::max(0.0, down(sig_val(a.lo), kFnRel, kTiny)), std::min(1.0, up(sig_val(a.hi), kFnRel, kTiny))};
}
Interval dtanh(Interval a) { return bump(a.lo, a.hi, dtanh_val, 1.0); }
Interval dsigmoid(Interval a) { return bump(a.lo, a.hi, dsig_val, 0.25); }

Interval zscore(Interval a, double mean, double std) {
  return {down((a.lo - mean) / std, kRel, kTiny), up((a.hi - mean) / std, kRel, kTiny)};
}

Interval inverse(double x) {
  const double y = 1.0 / x;
  return {down(y, kRel, 0), up(y, kRel, 0)};
}

Interval inverse(Interval x) { return {down(1.0 / x.hi, kRel, 0), up(1.0 / x.lo, kRel, 0)}; }

void matvec(const Eigen::MatrixXd& W, const Interval* x, const Eigen::VectorXd* b, Interval* out) {
  for (Eigen::Index i = 0; i < W.rows(); ++i) {
    double lo = 0, hi = 0, mag = 0;
    bool lo_inf = false, hi_inf = false, some_pos = false, some_neg = false;
    int n = 0;
    auto term = [&](double tl, double th) {
      if (std::isinf(tl)) lo_inf = true; else { lo += tl; mag += std::fabs(tl); }
      if (std::isinf(th)) hi_inf = true; else { hi += th; mag += std::fabs(th); }
      ++n;
    };
    for (Eigen::Index k = 0; k < W.cols(); ++k) {
      const double w = W(i, k);
      if (w == 0) continue;
      const Interval xk = x[k];
      if (w > 0) {
        term(w * xk.lo, w * xk.hi);
        some_pos |= xk.hi > 0;
        some_neg |= xk.lo < 0;
      } else {
        term(w * xk.hi, w * xk.lo);
        some_pos |= xk.lo < 0;
        some_neg |= xk.hi > 0;
      }
    }
    if (b != nullptr && (*b)(i) != 0) {
      term((*b)(i), (*b)(i));
      some_pos |= (*b)(i) > 0;
      some_neg |= (*b)(i) < 0;
    }
    // Dot-product rounding error <= n u sum|terms| (+ underflow); 2x margin, plus the final adds.
    const double err = (n + 3) * 2 * DBL_EPSILON * mag + (n + 3) * kTiny;
    Interval r{lo_inf ? -INFINITY : lo - err, hi_inf ? INFINITY : hi + err};
    if (!some_pos) r.hi = std::min(r.hi, 0.0);
    if (!some_neg) r.lo = std::max(r.lo, 0.0);
    out[i] = r;
  }
}

void mul(CRef alo, CRef ahi, CRef blo, CRef bhi, VRef olo, VRef ohi) {
  for (Eigen::Index k = 0; k < alo.size(); ++k) {
    const Interval r = mul(Interval{alo(k), ahi(k)}, Interval{blo(k), bhi(k)});
    olo(k) = r.lo;
    ohi(k) = r.hi;
  }
}

void add(CRef alo, CRef ahi, CRef blo, CRef bhi, VRef olo, VRef ohi) {
  for (Eigen::Index k = 0; k < alo.size(); ++k) {
    const double lo = down(alo(k) + blo(k), kRel, 0), hi = up(ahi(k) + bhi(k), kRel, 0);
    olo(k) = lo;
    ohi(k) = hi;
  }
}

namespace {
template <class F>
void each(CRef lo, CRef hi, VRef olo, VRef ohi, F f) {
  for (Eigen::Index k = 0; k < lo.size(); ++k) {
    const Interval r = f(Interval{lo(k), hi(k)});
    olo(k) = r.lo;
    ohi(k) = r.hi;
  }
}
}  // namespace

void tanh(CRef lo, CRef hi, VRef olo, VRef ohi) {
  each(lo, hi, olo, ohi, [](Interval a) { return tanh(a); });
}
void sigmoid(CRef lo, CRef hi, VRef olo, VRef ohi) {
  each(lo, hi, olo, ohi, [](Interval a) { return sigmoid(a); });
}
void dtanh(CRef lo, CRef hi, VRef olo, VRef ohi) {
  each(lo, hi, olo, ohi, [](Interval a) { return dtanh(a); });
}
void dsigmoid(CRef lo, CRef hi, VRef olo, VRef ohi) {
  each(lo, hi, olo, ohi, [](Interval a) { return dsigmoid(a); });
}

void MatMul::operator()(const Eigen::MatrixXd& W, const Eigen::MatrixXd& absW, const IMat& x,
                        const Eigen::VectorXd* b, IMat& out) {
  const Eigen::Index R = W.rows(), C = W.cols(), K = x.lo.cols();
  // A column with an infinite bound (a change-reading LSTM's input under "any history") has no
  // midpoint: it goes through the endpoint form below, where a zero weight contributes exactly 0
  // and only the rows that read an unbounded entry become unbounded. The midpoint form runs on the
  // finite columns only (those columns are zeroed in its copy).
  infinite_cols_.clear();
  for (Eigen::Index k = 0; k < K; ++k)
    if (!x.lo.col(k).allFinite() || !x.hi.col(k).allFinite()) infinite_cols_.push_back(k);
  const IMat* xs = &x;
  if (!infinite_cols_.empty()) {
    finite_ = x;
    for (Eigen::Index k : infinite_cols_) {
      finite_.lo.col(k).setZero();
      finite_.hi.col(k).setZero();
    }
    xs = &finite_;
  }
  midpoint_form(W, absW, *xs, b, out);
  for (Eigen::Index k : infinite_cols_) {
    col_in_.resize(static_cast<std::size_t>(C));
    col_out_.resize(static_cast<std::size_t>(R));
    for (Eigen::Index c = 0; c < C; ++c) col_in_[static_cast<std::size_t>(c)] = {x.lo(c, k), x.hi(c, k)};
    matvec(W, col_in_.data(), k == 0 ? b : nullptr, col_out_.data());
    for (Eigen::Index i = 0; i < R; ++i) {
      out.lo(i, k) = col_out_[static_cast<std::size_t>(i)].lo;
      out.hi(i, k) = col_out_[static_cast<std::size_t>(i)].hi;
    }
  }
}

void MatMul::midpoint_form(const Eigen::MatrixXd& W, const Eigen::MatrixXd& absW, const IMat& x,
                           const Eigen::VectorXd* b, IMat& out) {
  const Eigen::Index R = W.rows(), C = W.cols(), K = x.lo.cols();
  // Midpoint and radius with [xc - xr, xc + xr] containing [lo, hi] despite rounding (a point
  // interval stays a point: its midpoint is exact and its radius 0). Finite bounds only.
  xc_ = 0.5 * (x.lo + x.hi);
  xr_ = (x.hi - xc_).cwiseMax(xc_ - x.lo) * (1 + 2 * DBL_EPSILON);
  xm_ = xc_.cwiseAbs() + xr_;
  mid_.resize(R, K);
  rad_.resize(R, K);
  mag_.resize(R, K);
  mid_.noalias() = W * xc_;
  rad_.noalias() = absW * xr_;
  mag_.noalias() = absW * xm_;
  out.resize(R, K);
  out.lo = mid_ - rad_;
  out.hi = mid_ + rad_;
  if (b != nullptr) {
    out.lo.col(0) += *b;
    out.hi.col(0) += *b;
    mag_.col(0) += b->cwiseAbs();
  }
  // |computed - exact| <= (C u + 3 u) mag for the two products and the adds; 2x margin.
  const double rel = static_cast<double>(C + 3) * 2 * DBL_EPSILON, abs = static_cast<double>(C + 3) * kTiny;
  for (Eigen::Index k = 0; k < K; ++k)
    for (Eigen::Index i = 0; i < R; ++i) {
      const double err = rel * mag_(i, k) + abs;
      double lo = out.lo(i, k) - err, hi = out.hi(i, k) + err;
      // Where the widening may have crossed zero, decide the exact sign from the terms' signs
      // (weights and endpoints are exact doubles): hi <= 0 exactly if no term of the upper sum is
      // positive, lo >= 0 if no term of the lower sum is negative.
      if (hi > 0 && hi <= 2 * err) {
        bool pos = b != nullptr && k == 0 && (*b)(i) > 0;
        for (Eigen::Index c = 0; c < C && !pos; ++c) {
          const double w = W(i, c);
          pos = (w > 0 && x.hi(c, k) > 0) || (w < 0 && x.lo(c, k) < 0);
        }
        if (!pos) hi = 0;
      }
      if (lo < 0 && -lo <= 2 * err) {
        bool neg = b != nullptr && k == 0 && (*b)(i) < 0;
        for (Eigen::Index c = 0; c < C && !neg; ++c) {
          const double w = W(i, c);
          neg = (w > 0 && x.lo(c, k) < 0) || (w < 0 && x.hi(c, k) > 0);
        }
        if (!neg) lo = 0;
      }
      out.lo(i, k) = lo;
      out.hi(i, k) = hi;
    }
}

}  // namespace racer::iv
