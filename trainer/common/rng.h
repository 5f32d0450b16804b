#pragma once
// Seeded random numbers for training (initial weights, batch order, rollout starts) and for the
// verifier's counterexample search: xoshiro256** seeded through splitmix64. Owning the generator
// (instead of std::mt19937 + std:: distributions, whose outputs differ between standard libraries)
// makes a seed mean the same initial weights, batch order and counterexamples on every machine, and
// its 256-bit state is small enough to store in a checkpoint so a resumed run continues the exact
// stream. It lives in common/ because train/ and certify/ both draw from it.
#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace racer {

class SeededRng {
 public:
  using State = std::array<std::uint64_t, 4>;

  explicit SeededRng(std::uint64_t seed = 0);

  std::uint64_t next_u64();
  // Uniform in [0, 1) with 53 random bits.
  double uniform();
  // Uniform in [lo, hi).
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  // Uniform integer in [0, n) without modulo bias (Lemire's multiply-and-reject); n > 0.
  std::uint64_t below(std::uint64_t n);

  const State& state() const { return s_; }
  void set_state(const State& s) { s_ = s; }

 private:
  State s_{};
};

// Fisher-Yates shuffle of 0..n-1 (what one epoch's batch order is drawn from).
std::vector<std::size_t> random_permutation(std::size_t n, SeededRng& rng);

}  // namespace racer
