#pragma once
// Interval arithmetic for the certifier (certify.h): enclosures of sets of reals by [lo, hi] with
// double endpoints. Every operation returns an interval that contains the exact real result for
// every choice of real inputs inside the input intervals, ROUNDING INCLUDED: results are widened
// outward after round-to-nearest arithmetic (relative error bounds with a factor-2 safety margin,
// plus a tiny absolute term where underflow can occur), so a "proved" sign is never a rounding
// artefact. Widening never flips a sign that the inputs fix exactly (e.g. a sum of terms that are
// all <= 0 keeps hi <= 0): the sign-constrained nets of the tests are proved exactly at 0.
//
// Scalar ops (Interval) serve the once-per-run history bounds and the tests; the array/matrix ops
// (vectors, IMat) serve the per-box propagation; the matrix products go through Eigen.
#include <vector>

#include <Eigen/Core>

namespace racer::iv {

struct Interval {
  double lo = 0, hi = 0;
  bool contains(double x) const { return lo <= x && x <= hi; }
};

// Widening helpers: exact value within |x| * rel + abs of the computed x.
double down(double x, double rel, double abs);
double up(double x, double rel, double abs);

Interval add(Interval a, Interval b);
// Four-corner product; infinite bounds allowed (an endpoint 0 times an infinite one counts 0).
Interval mul(Interval a, Interval b);
Interval mul(double w, Interval a);
// Both enclose the same set, so the intersection does too (never empty for sound inputs).
Interval intersect(Interval a, Interval b);
Interval tanh(Interval a);
Interval sigmoid(Interval a);
Interval dtanh(Interval a);     // {1 - tanh(x)^2 : x in a}
Interval dsigmoid(Interval a);  // {sig(x)(1 - sig(x)) : x in a}
// (x - mean) / std for std > 0 (the network's z-score).
Interval zscore(Interval a, double mean, double std);
// 1 / x for x > 0: of an exact double (a z-score's 1 / std, a gain's inverse), and of an interval.
Interval inverse(double x);
Interval inverse(Interval x);
// Endpoint form of W x + b for possibly infinite x (zero weights are skipped, so 0 * inf never
// occurs); used for the history bounds, where the layer-0 input of an arbitrary history is unbounded.
void matvec(const Eigen::MatrixXd& W, const Interval* x, const Eigen::VectorXd* b, Interval* out);

// Element-wise ops on interval vectors given as (lo, hi) pairs of equal length; outputs may alias
// inputs. Ref parameters take matrix columns and segments without copies.
using CRef = Eigen::Ref<const Eigen::VectorXd>;
using VRef = Eigen::Ref<Eigen::VectorXd>;
void mul(CRef alo, CRef ahi, CRef blo, CRef bhi, VRef olo, VRef ohi);  // four-corner products
void add(CRef alo, CRef ahi, CRef blo, CRef bhi, VRef olo, VRef ohi);
void tanh(CRef lo, CRef hi, VRef olo, VRef ohi);      // monotone images
void sigmoid(CRef lo, CRef hi, VRef olo, VRef ohi);
void dtanh(CRef lo, CRef hi, VRef olo, VRef ohi);     // derivative ranges
void dsigmoid(CRef lo, CRef hi, VRef olo, VRef ohi);

// An interval matrix: columns are separate interval vectors (value, tangents).
struct IMat {
  Eigen::MatrixXd lo, hi;
  void resize(Eigen::Index r, Eigen::Index c) {
    if (lo.rows() != r || lo.cols() != c) {
      lo.resize(r, c);
      hi.resize(r, c);
    }
  }
  void set_zero() {
    lo.setZero();
    hi.setZero();
  }
};

// out = W x (+ b on column 0 when b != nullptr) for a point matrix W and interval matrix x, in
// midpoint-radius form (exact range for a point matrix, then widened by the dot products' rounding
// error bound). Columns with an infinite bound have no midpoint and go through the endpoint form
// of matvec (zero weights skipped, so 0 * inf never occurs). absW = |W| (precomputed by the
// caller). Scratch members avoid per-call allocation.
class MatMul {
 public:
  void operator()(const Eigen::MatrixXd& W, const Eigen::MatrixXd& absW, const IMat& x, const Eigen::VectorXd* b,
                  IMat& out);

 private:
  void midpoint_form(const Eigen::MatrixXd& W, const Eigen::MatrixXd& absW, const IMat& x, const Eigen::VectorXd* b,
                     IMat& out);

  Eigen::MatrixXd mid_, rad_, xc_, xr_, xm_, mag_;
  std::vector<Eigen::Index> infinite_cols_;
  IMat finite_;
  std::vector<Interval> col_in_, col_out_;
};

}  // namespace racer::iv
