#pragma once
// The project's one random-number core: xoshiro256** seeded through splitmix64 (both public
// domain, Blackman & Vigna). Small, fast and fully specified, unlike std:: engines' seeding and
// std:: distributions, so a seed means the same stream on every machine. The trainer's and the verifier's SeededRng
// (common/rng.h) and the synthetic track's streams (data/deterministic.h) seed it and draw from it
// each in their own way.
#include <array>
#include <cstdint>

namespace racer {

// One splitmix64 step: advances x and returns the next output.
inline std::uint64_t splitmix64(std::uint64_t& x) {
  std::uint64_t z = (x += 0x9E3779B97F4A7C15ULL);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

// One xoshiro256** step on the state s (which must not be all zero).
inline std::uint64_t xoshiro256ss_next(std::array<std::uint64_t, 4>& s) {
  const auto rotl = [](std::uint64_t x, int k) { return (x << k) | (x >> (64 - k)); };
  const std::uint64_t result = rotl(s[1] * 5, 7) * 9;
  const std::uint64_t t = s[1] << 17;
  s[2] ^= s[0];
  s[3] ^= s[1];
  s[1] ^= s[2];
  s[0] ^= s[3];
  s[2] ^= t;
  s[3] = rotl(s[3], 45);
  return result;
}

}  // namespace racer
