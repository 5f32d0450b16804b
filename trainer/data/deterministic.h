#pragma once
// Arithmetic that gives the same bits on every machine, for the synthetic test track (synth.h:
// the same seed writes the same bytes anywhere). libm's exp/log/sin are not required to be
// correctly rounded, so glibc, musl and macOS may differ in the last bit; these are built from
// exactly rounded operations only (+, -, *, /, sqrt, floor, frexp, ldexp), accurate to ~1e-16
// relative. The random numbers are the project's xoshiro256** core (common/xoshiro.h) with their
// own seeding, uniform and normal draws.
#include <array>
#include <cstddef>
#include <cstdint>

namespace racer::synth {

inline constexpr double kTwoPi = 6.28318530717958623200e+00;

double det_exp(double x);  // |x| < 700
double det_log(double x);  // finite x > 0
double det_sin(double x);  // moderate |x| (the track's phases stay below 1e3)
double det_cos(double x);

// One stream of random numbers: (seed, stream) pairs give independent streams.
class Rng {
 public:
  Rng(std::uint64_t seed, std::uint64_t stream);
  std::uint64_t next();
  // Uniform on the open interval (0, 1): 53 random bits, centred, so log() never sees 0.
  double uniform01();
  double uniform(double lo, double hi);
  std::size_t index(std::size_t n);  // uniform on 0 .. n-1
  // Standard normal by Box-Muller; the second value of each pair is kept for the next call.
  double normal();

 private:
  std::array<std::uint64_t, 4> s_{};
  double spare_ = 0.0;
  bool has_spare_ = false;
};

}  // namespace racer::synth
