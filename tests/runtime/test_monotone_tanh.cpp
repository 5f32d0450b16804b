// runtime/monotone_tanh.h over every float: monotone as rounded (the fp32 half of certify's claim
// for networks rational by their sign pattern), within 2.5e-7 of the double tanh, odd, and NaN and
// infinities handled. And why it exists: Eigen's vectorised tanh steps down between neighbouring
// floats.
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <limits>

#include <gtest/gtest.h>

#include "runtime/monotone_tanh.h"

namespace racer {
namespace {

namespace ei = Eigen::internal;
using Packet = ei::packet_traits<float>::type;
constexpr int kP = ei::packet_traits<float>::size;

#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
constexpr bool kSanitized = true;
#else
constexpr bool kSanitized = false;
#endif

float from_bits(std::uint32_t u) {
  float f;
  std::memcpy(&f, &u, sizeof f);
  return f;
}

// The k-th finite float in increasing order: k = 0 is -FLT_MAX, then up through -0 and +0 (both
// visited) to +FLT_MAX at kFiniteFloats - 1.
constexpr std::int64_t kNegative = 0x7F800000LL;  // bit patterns 0x80000000 .. 0xFF7FFFFF
constexpr std::int64_t kFiniteFloats = 2 * kNegative;
float ordered(std::int64_t k) {
  return k < kNegative ? from_bits(static_cast<std::uint32_t>(0xFF7FFFFFLL - k))
                       : from_bits(static_cast<std::uint32_t>(k - kNegative));
}

template <class F>
Packet apply(F&& f, const float* in) {
  return f(ei::ploadu<Packet>(in));
}

struct Scan {
  std::int64_t pairs = 0, steps_down = 0;
  double max_error = 0;
  float worst_x = 0;
};

// Neighbouring floats x < y from `first` to `last` (ordered() indices, stride apart), f applied in
// packets; the error against the double tanh on every `error_stride`-th one.
template <class F>
Scan scan(F&& f, std::int64_t first, std::int64_t last, std::int64_t stride, std::int64_t error_stride) {
  Scan out;
  alignas(64) float in[kP], y[kP];
  float prev = -std::numeric_limits<float>::infinity();
  std::int64_t seen = 0;
  for (std::int64_t k = first; k <= last; k += stride * kP) {
    int n = 0;
    for (; n < kP && k + n * stride <= last; ++n) in[n] = ordered(k + n * stride);
    for (int i = n; i < kP; ++i) in[i] = in[n - 1];
    ei::pstoreu(y, apply(f, in));
    for (int i = 0; i < n; ++i, ++seen) {
      if (seen > 0) {
        ++out.pairs;
        if (y[i] < prev) ++out.steps_down;
      }
      prev = y[i];
      if (seen % error_stride == 0) {
        const double e = std::abs(static_cast<double>(y[i]) - std::tanh(static_cast<double>(in[i])));
        if (e > out.max_error) {
          out.max_error = e;
          out.worst_x = in[i];
        }
      }
    }
  }
  return out;
}

const auto kMonotone = [](const Packet& x) { return kernels::monotone_tanh(x); };

TEST(MonotoneTanh, NeverStepsDownBetweenNeighbouringFloatsAndStaysWithin2p5e7OfTanh) {
  // Every finite float, in order (about 4.3e9; about 15 s here). Sanitizer builds check every 257th
  // float only: the kernel is the same code, and the full scan would cost them minutes.
  const std::int64_t stride = kSanitized ? 257 : 1;
  const Scan s = scan(kMonotone, 0, kFiniteFloats - 1, stride, kSanitized ? 1 : 61);
  if (kSanitized) std::printf("sanitizer build: every %lld-th float only\n", static_cast<long long>(stride));
  EXPECT_EQ(s.steps_down, 0) << "of " << s.pairs << " neighbouring pairs";
  EXPECT_GT(s.pairs, kSanitized ? 16000000LL : 4000000000LL);
  EXPECT_LT(s.max_error, 2.5e-7) << "at x = " << s.worst_x;
  std::printf("%lld pairs, 0 steps down; max |error| %.3g at x = %.9g\n", static_cast<long long>(s.pairs), s.max_error,
              static_cast<double>(s.worst_x));
}

float one(float x) {
  alignas(64) float in[kP], y[kP];
  for (float& v : in) v = x;
  ei::pstoreu(y, kMonotone(ei::ploadu<Packet>(in)));
  return y[0];
}

TEST(MonotoneTanh, IsOddExactAtZeroAndHandlesInfinitiesAndNaN) {
  const float inf = std::numeric_limits<float>::infinity();
  EXPECT_TRUE(std::isnan(one(std::numeric_limits<float>::quiet_NaN())));
  EXPECT_EQ(one(0.0f), 0.0f);
  EXPECT_FALSE(std::signbit(one(0.0f)));
  EXPECT_TRUE(std::signbit(one(-0.0f)));
  // Beyond the clamp at 9 the value is tanh(9) as computed: the float next below 1 (tanh(9) is
  // 1 - 3.0e-8), within 6e-8 of the true value for every larger x.
  const float top = one(9.0f);
  EXPECT_EQ(top, std::nextafter(1.0f, 0.0f));
  EXPECT_EQ(one(inf), top);
  EXPECT_EQ(one(-inf), -top);
  EXPECT_EQ(one(-30.0f), -top);
  for (const float x : {1e-30f, 1e-6f, 0.3f, 0.9f, 2.5f, 4.0f, 7.5f}) {
    EXPECT_EQ(one(-x), -one(x)) << x;
    EXPECT_NEAR(one(x), std::tanh(static_cast<double>(x)), 2.5e-7) << x;
  }
}

// ordered()'s index of x.
std::int64_t index_of(float x) {
  std::uint32_t u;
  std::memcpy(&u, &x, sizeof u);
  return std::signbit(x) ? 0xFF7FFFFFLL - u : kNegative + u;
}

TEST(MonotoneTanh, EigensApproximateTanhStepsDownWhereThisOneDoesNot) {
  // Why the dense layers do not use Eigen's tanh: its rounding steps down between neighbouring
  // floats (14.7 million times over all floats, measured once; the largest step, 4.2e-7, near
  // x = -4), which lets an fp32 network break a sign its weights' pattern guarantees.
  const std::int64_t lo = index_of(-4.25f), hi = index_of(-3.75f);
  const Scan eigen = scan([](const Packet& x) { return ei::ptanh(x); }, lo, hi, 1, 1);
  const Scan ours = scan(kMonotone, lo, hi, 1, 1);
  EXPECT_GT(eigen.steps_down, 0) << "of " << eigen.pairs << " pairs on [-4.25, -3.75]";
  EXPECT_EQ(ours.steps_down, 0) << "of " << ours.pairs << " pairs on [-4.25, -3.75]";
  std::printf("[-4.25, -3.75]: Eigen's tanh steps down %lld times in %lld pairs, the monotone one 0 times\n",
              static_cast<long long>(eigen.steps_down), static_cast<long long>(eigen.pairs));
}

}  // namespace
}  // namespace racer
