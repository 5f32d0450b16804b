#pragma once
// Central-difference gradient checks for the autodiff tests.
#include <cmath>
#include <functional>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <gtest/gtest.h>

namespace racer::test {

inline Eigen::MatrixXd random_matrix(std::mt19937& rng, Eigen::Index r, Eigen::Index c, double lo = -1, double hi = 1) {
  std::uniform_real_distribution<double> u(lo, hi);
  Eigen::MatrixXd m(r, c);
  for (Eigen::Index j = 0; j < c; ++j)
    for (Eigen::Index i = 0; i < r; ++i) m(i, j) = u(rng);
  return m;
}

// Central difference of f at x along element k, step h (relative to the element's size).
inline double central_difference(const std::function<double()>& f, double& x, double h) {
  const double x0 = x;
  const double step = h * std::max(1.0, std::abs(x0));
  x = x0 + step;
  const double fp = f();
  x = x0 - step;
  const double fm = f();
  x = x0;
  return (fp - fm) / (2 * step);
}

// Relative error of an analytic gradient against central differences, over one parameter block:
// ||g - fd|| / max(||fd||, tiny). The tests require <= 1e-6 per block.
inline double relative_error(const Eigen::MatrixXd& g, const Eigen::MatrixXd& fd) {
  const double scale = std::max(fd.norm(), 1e-12);
  return (g - fd).norm() / scale;
}

// Finite-difference gradient of f w.r.t. every element of x (f reads x).
inline Eigen::MatrixXd fd_gradient(const std::function<double()>& f, Eigen::MatrixXd& x, double h = 1e-6) {
  Eigen::MatrixXd g(x.rows(), x.cols());
  for (Eigen::Index j = 0; j < x.cols(); ++j)
    for (Eigen::Index i = 0; i < x.rows(); ++i) g(i, j) = central_difference(f, x(i, j), h);
  return g;
}

}  // namespace racer::test
