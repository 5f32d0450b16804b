#pragma once
// Symbolic intervals for the history bounds of HistoryClaim::kBox: each quantity is an affine form
// in the history rows' coordinates plus an interval remainder,
//   x_k  in  c_k + sum_j G_kj eps_j + [-e_k, e_k],   eps_j in [-1, 1]  (one per history row and s, v, r).
// Plain intervals lose the correlation between neurons that mix the same inputs through W_hh, and
// their width roughly doubles per LSTM step (the wrapping effect); the affine part keeps those
// correlations exact through every linear map. Nonlinearities are linearised (the DeepZ/affine-
// arithmetic transformer: slope = the smaller endpoint derivative, offset range into the remainder)
// and products keep their linear terms, the quadratic one going into the remainder. Every step
// widens the remainder by a bound on its own rounding error, like interval.h, so the forms stay
// sound enclosures in floating point.
#include <Eigen/Core>

#include "certify/interval.h"

namespace racer::iv {

struct SymVec {
  Eigen::VectorXd c;  // n
  Eigen::MatrixXd G;  // n x m (m noise symbols)
  Eigen::VectorXd e;  // n, >= 0

  Eigen::Index size() const { return c.size(); }
  Interval concretize(Eigen::Index k) const;
  // Replaces entry k by a plain interval where that is tighter (both enclose the same set).
  void tighten(Eigen::Index k, Interval x);
  // Appends zero columns up to m symbols (operands of one op must share the symbol set).
  void pad(Eigen::Index m);
  // Turns the remainders into fresh symbols (one per entry; exact), so that what later steps mix
  // through a weight matrix keeps its cancellations instead of adding up in absolute value.
  // Returns the new symbol count.
  Eigen::Index consolidate(Eigen::Index m);
};

SymVec sym_stack(const SymVec& a, const SymVec& b);
SymVec sym_rows(const SymVec& a, Eigen::Index start, Eigen::Index n);
SymVec sym_linear(const Eigen::MatrixXd& W, const SymVec& x, const Eigen::VectorXd& b);
SymVec sym_add(const SymVec& x, const SymVec& y);
SymVec sym_mul(const SymVec& x, const SymVec& y);
enum class Activation { kSigmoid, kTanh };
SymVec sym_activation(const SymVec& x, Activation f);

}  // namespace racer::iv
