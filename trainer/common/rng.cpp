#include "common/rng.h"

#include <numeric>

#include "common/xoshiro.h"

namespace racer {
namespace {

// __extension__ keeps -Wpedantic quiet about the GCC/Clang 128-bit type Lemire's method needs.
__extension__ typedef unsigned __int128 U128;

}  // namespace

SeededRng::SeededRng(std::uint64_t seed) {
  // splitmix64 spreads even seeds 0, 1, 2 over the whole state (xoshiro must not start all-zero).
  std::uint64_t x = seed;
  for (auto& word : s_) word = splitmix64(x);
}

std::uint64_t SeededRng::next_u64() { return xoshiro256ss_next(s_); }

double SeededRng::uniform() { return static_cast<double>(next_u64() >> 11) * 0x1.0p-53; }

std::uint64_t SeededRng::below(std::uint64_t n) {
  // Lemire (2019): the high word of x*n is uniform in [0, n) once the biased low range is rejected.
  U128 m = static_cast<U128>(next_u64()) * n;
  auto low = static_cast<std::uint64_t>(m);
  if (low < n) {
    const std::uint64_t threshold = (0 - n) % n;
    while (low < threshold) {
      m = static_cast<U128>(next_u64()) * n;
      low = static_cast<std::uint64_t>(m);
    }
  }
  return static_cast<std::uint64_t>(m >> 64);
}

std::vector<std::size_t> random_permutation(std::size_t n, SeededRng& rng) {
  std::vector<std::size_t> p(n);
  std::iota(p.begin(), p.end(), std::size_t{0});
  for (std::size_t i = n; i > 1; --i) {
    const auto j = static_cast<std::size_t>(rng.below(i));
    std::swap(p[i - 1], p[j]);
  }
  return p;
}

}  // namespace racer
