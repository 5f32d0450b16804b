#include "data/deterministic.h"

#include <algorithm>
#include <cmath>

#include "common/xoshiro.h"

// Fused multiply-adds round differently from a multiply then an add. GCC does not contract in ISO
// C++ mode (-std=c++20); Clang does unless told not to, here.
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#endif

namespace racer::synth {
namespace {

constexpr double kPi = 3.14159265358979311600e+00;
constexpr double kHalfPi = 1.57079632679489655800e+00;
constexpr double kTwoPiLo = 2.44929359829470635445e-16;  // 2 pi - kTwoPi
// ln 2 split as in fdlibm: kLn2Hi has trailing zero bits, so k * kLn2Hi is exact for |k| < 2^20.
constexpr double kLn2Hi = 6.93147180369123816490e-01;
constexpr double kLn2Lo = 1.90821492927058770002e-10;
constexpr double kInvLn2 = 1.44269504088896338700e+00;
constexpr double kSqrtHalf = 7.07106781186547572737e-01;

// Series coefficients, computed at compile time (IEEE division, correctly rounded) so the loops
// below multiply instead of divide.
constexpr std::array<double, 26> kInverse = [] {
  std::array<double, 26> c{};
  for (int n = 1; n < 26; ++n) c[n] = 1.0 / n;
  return c;
}();
constexpr std::array<double, 13> kSinFactor = [] {  // 1 / ((2n)(2n+1))
  std::array<double, 13> c{};
  for (int n = 1; n < 13; ++n) c[n] = 1.0 / ((2.0 * n) * (2.0 * n + 1.0));
  return c;
}();

}  // namespace

// exp(x) for |x| < 700: x = k ln2 + r with |r| <= ln2/2, Taylor series of degree 17 in r.
double det_exp(double x) {
  const double k = std::floor(x * kInvLn2 + 0.5);
  const double r = (x - k * kLn2Hi) - k * kLn2Lo;
  double p = 1.0;
  for (int n = 17; n >= 1; --n) p = 1.0 + p * r * kInverse[n];
  return std::ldexp(p, static_cast<int>(k));
}

// log(x) for finite x > 0: x = m 2^e with m in [sqrt(1/2), sqrt(2)), log m = 2 atanh((m-1)/(m+1)).
double det_log(double x) {
  int e = 0;
  double m = std::frexp(x, &e);
  if (m < kSqrtHalf) {
    m *= 2.0;
    --e;
  }
  const double z = (m - 1.0) / (m + 1.0);  // |z| <= 0.1716
  const double z2 = z * z;
  double sum = 0.0;
  for (int n = 25; n >= 1; n -= 2) sum = kInverse[n] + z2 * sum;
  const double de = static_cast<double>(e);
  return de * kLn2Hi + (de * kLn2Lo + 2.0 * z * sum);
}

// sin(x) for moderate |x| (phases here stay below 1e3): reduce to [-pi/2, pi/2], Taylor degree 25.
double det_sin(double x) {
  const double q = std::floor(x / kTwoPi + 0.5);
  double y = (x - q * kTwoPi) - q * kTwoPiLo;
  if (y > kHalfPi) {
    y = kPi - y;
  } else if (y < -kHalfPi) {
    y = -kPi - y;
  }
  const double y2 = y * y;
  double p = 1.0;
  for (int n = 12; n >= 1; --n) p = 1.0 - p * y2 * kSinFactor[n];
  return y * p;
}

double det_cos(double x) { return det_sin(x + kHalfPi); }

Rng::Rng(std::uint64_t seed, std::uint64_t stream) {
  std::uint64_t x = seed;
  std::uint64_t h = splitmix64(x) ^ (stream * 0xD1B54A32D192ED03ULL);
  for (auto& w : s_) w = splitmix64(h);
}

std::uint64_t Rng::next() { return xoshiro256ss_next(s_); }

double Rng::uniform01() { return (static_cast<double>(next() >> 11) + 0.5) * 0x1.0p-53; }

double Rng::uniform(double lo, double hi) { return lo + (hi - lo) * uniform01(); }

std::size_t Rng::index(std::size_t n) {
  return std::min(n - 1, static_cast<std::size_t>(uniform01() * static_cast<double>(n)));
}

double Rng::normal() {
  if (has_spare_) {
    has_spare_ = false;
    return spare_;
  }
  const double radius = std::sqrt(-2.0 * det_log(uniform01()));
  const double angle = kTwoPi * uniform01();
  spare_ = radius * det_sin(angle);
  has_spare_ = true;
  return radius * det_cos(angle);
}

}  // namespace racer::synth
