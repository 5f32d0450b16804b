#include "data/dataset.h"

#include <bit>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <stdexcept>

#include "common/error.h"

namespace racer {

int target_steps(const Trajectory& trajectory, double interval_s) {
  const auto fail = [&](const std::string& why) {
    throw InputError(trajectory.source, 0, "",
                     "acceleration target interval " + std::to_string(interval_s) + " s: " + why);
  };
  if (!std::isfinite(interval_s) || interval_s <= 0.0) fail("must be a positive number of seconds");
  if (!(trajectory.dt > 0.0)) fail("the data has no positive time step");
  const double steps = interval_s / trajectory.dt;
  const double whole = std::round(steps);
  // The target differences speeds k rows apart, so the interval must be k rows exactly; a silent
  // rounding would train on a different target than the one asked for.
  if (std::abs(steps - whole) > 1e-6 || whole < 1.0) {
    fail("is not a whole number of time steps (dt = " + std::to_string(trajectory.dt) + " s gives " +
         std::to_string(steps) + " steps)");
  }
  if (whole >= static_cast<double>(trajectory.size())) {
    fail("spans " + std::to_string(static_cast<long long>(whole)) + " steps but the data has only " +
         std::to_string(trajectory.size()) + " rows");
  }
  return static_cast<int>(whole);
}

std::vector<double> target_acceleration(const Trajectory& trajectory, int k) {
  if (k < 1) throw std::invalid_argument("target_acceleration: k must be >= 1");
  const std::size_t n = trajectory.size();
  const std::size_t ks = static_cast<std::size_t>(k);
  std::vector<double> a(n, std::numeric_limits<double>::quiet_NaN());
  const double span = static_cast<double>(k) * trajectory.dt;
  for (std::size_t t = 0; t + ks < n; ++t) a[t] = (trajectory.v[t + ks] - trajectory.v[t]) / span;
  return a;
}

SplitRows chronological_split(std::size_t n, double f_train, double f_val) {
  if (!(f_train > 0.0) || !(f_val >= 0.0) || !(f_train + f_val <= 1.0)) {
    throw InputError("split fractions train " + std::to_string(f_train) + ", validation " + std::to_string(f_val) +
                     ": need train > 0, validation >= 0 and train + validation <= 1");
  }
  SplitRows s;
  s.n = n;
  // Python's int(f * n) truncates the same IEEE product, so the boundaries match the reference's
  // row for row (e.g. (0.8 + 0.1) * n is computed as the sum first, as it does).
  const double dn = static_cast<double>(n);
  s.train_end = static_cast<std::size_t>(f_train * dn);
  s.val_end = static_cast<std::size_t>((f_train + f_val) * dn);
  if (s.val_end > n) s.val_end = n;
  if (s.train_end > s.val_end) s.train_end = s.val_end;
  return s;
}

std::vector<std::size_t> window_ends(const std::vector<double>& a, std::size_t lo, std::size_t hi, int L, int k) {
  if (L < 1 || k < 0) throw std::invalid_argument("window_ends: need L >= 1 and k >= 0");
  if (hi > a.size() || lo > hi) throw std::invalid_argument("window_ends: rows [lo, hi) outside the data");
  std::vector<std::size_t> out;
  const std::size_t first = lo + static_cast<std::size_t>(L) - 1;
  const std::size_t ks = static_cast<std::size_t>(k);
  if (hi < ks) return out;
  const std::size_t end = hi - ks;  // t + k < hi
  for (std::size_t t = first; t < end; ++t) {
    if (std::isfinite(a[t])) out.push_back(t);
  }
  return out;
}

std::string fingerprint(const Trajectory& trajectory) {
  // FNV-1a 64 over the IEEE bits of dt and every value (t, then vl, v, s), fed least significant
  // byte first so the fingerprint is the same on any machine.
  std::uint64_t h = 0xcbf29ce484222325ULL;
  const auto feed = [&h](double x) {
    const auto bits = std::bit_cast<std::uint64_t>(x);
    for (int b = 0; b < 8; ++b) {
      h ^= (bits >> (8 * b)) & 0xffU;
      h *= 0x100000001b3ULL;
    }
  };
  feed(trajectory.dt);
  for (const auto* series : {&trajectory.t, &trajectory.vl, &trajectory.v, &trajectory.s}) {
    for (double x : *series) feed(x);
  }
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(h));
  return buf;
}

}  // namespace racer
