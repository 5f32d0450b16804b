#pragma once
// An fp32 tanh that is monotone as computed, not only as the function it approximates.
//
// Why: a rational-by-construction network (models/net_monotone.h) keeps its signs in fp32 only if
// every operation on the path from the current state to the command is non-decreasing (or
// non-increasing, by a weight's sign) in its argument AS ROUNDED. IEEE-754 +, -, *, / and fma are
// correctly rounded, and rounding is monotone, so fl(x + c), fl(w x) (w >= 0), fma(w, x, c) and
// min/max are monotone in x; the kernels' sums are chains of such fmas. Eigen's vectorised tanh is
// a rational approximation whose rounding is not: over every float, 14.7 million adjacent pairs step
// down (by up to 4.2e-7, near x = -4), so the fp32 network could break a sign a proof of the double
// network promises. This one is built from monotone steps only:
//   a = min(|x|, 9)                          (tanh(9) = 1 - 3e-8 gives the float next below 1:
//                                             within 6e-8 of tanh for every larger |x|)
//   y = a / 16                               (exact: a power of two)
//   E = y q(y), q = sum_{n=0..8} y^n/(n+1)!  (Horner: positive coefficients, y >= 0, so every fma
//                                             is non-decreasing in both its arguments; E = expm1(y))
//   E <- E (E + 2), 5 times                  (expm1(2y) = expm1(y)(expm1(y) + 2): products and sums
//                                             of non-negative non-decreasing terms; E = expm1(32 y)
//                                             = expm1(2a))
//   t = 1 - 2 / (E + 2)                      (= tanh(a); each step monotone in E)
//   tanh(x) = t with x's sign                (odd; t(0) = 0 exactly, so the two halves meet)
// Every step is non-decreasing, so the composition is: t(next float after x) >= t(x), for every x.
// tests/runtime/test_monotone_tanh.cpp checks exactly that over all 2^32 floats, with the error
// against the double tanh (2.2e-7 at most, below Eigen's 2.9e-7). The truncated series errs by less
// than 2e-9 relative at y = 9/16; the doublings keep the relative error of E within a few ulps where
// tanh is sensitive to it. NaN propagates (the min keeps it); +-inf gives +-tanh(9).
// Cost: more work per element than Eigen's tanh (a division and a serial chain), paid only in the
// dense layers, whose width is small next to the LSTM's gates; bench_runtime's "(Eigen's tanh)"
// rows print the difference per call (the LSTM keeps Eigen's functions: in the
// sign pattern its branch is free, so their monotonicity does not matter to the proof).
#include <Eigen/Core>

namespace racer::kernels {

template <class Packet>
inline Packet monotone_tanh(const Packet& x) {
  namespace ei = Eigen::internal;
  using Scalar = typename ei::unpacket_traits<Packet>::type;
  const auto c = [](double v) { return ei::pset1<Packet>(static_cast<Scalar>(v)); };
  const Packet a = ei::pmin<Eigen::PropagateNaN>(ei::pabs(x), c(9.0));
  const Packet y = ei::pmul(a, c(1.0 / 16.0));
  // q(y) = 1 + y/2! + y^2/3! + ... + y^8/9!, highest coefficient first.
  constexpr double kInverseFactorials[] = {1.0 / 362880, 1.0 / 40320, 1.0 / 5040, 1.0 / 720, 1.0 / 120,
                                           1.0 / 24,     1.0 / 6,     1.0 / 2,    1.0};
  Packet q = c(kInverseFactorials[0]);
  for (int n = 1; n < 9; ++n) q = ei::pmadd(q, y, c(kInverseFactorials[n]));
  const Packet two = c(2.0);
  Packet e = ei::pmul(y, q);
  for (int i = 0; i < 5; ++i) e = ei::pmul(e, ei::padd(e, two));
  const Packet t = ei::psub(c(1.0), ei::pdiv(two, ei::padd(e, two)));
  return ei::por(t, ei::pand(x, c(-0.0)));  // t >= 0: OR-ing in x's sign bit negates it for x < 0
}

}  // namespace racer::kernels
