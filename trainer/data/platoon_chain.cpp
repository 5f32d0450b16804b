#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include "common/error.h"
#include "data/readers.h"

namespace racer {
namespace {

// RMS of a[k] - b[k - lag] over the rows both have, and how many those are.
std::pair<double, std::size_t> shifted_rms(const std::vector<double>& a, const std::vector<double>& b, long lag) {
  double ss = 0.0;
  std::size_t n = 0;
  const long na = static_cast<long>(a.size()), nb = static_cast<long>(b.size());
  for (long k = std::max(0L, lag); k < na && k - lag < nb; ++k) {
    const double d = a[static_cast<std::size_t>(k)] - b[static_cast<std::size_t>(k - lag)];
    ss += d * d;
    ++n;
  }
  return {n ? std::sqrt(ss / static_cast<double>(n)) : std::numeric_limits<double>::infinity(), n};
}

}  // namespace

PlatoonChain read_platoon_chain(const std::vector<std::filesystem::path>& files, const ReadOptions& options,
                                int max_offset_rows, double tolerance_mps) {
  if (files.empty()) throw InputError("a platoon chain needs at least one pair file");
  std::vector<Trajectory> links;
  for (const auto& f : files) links.push_back(read_trajectory(f, options, 0));
  // c[i]: platoon row g (before the cut) is row g - c[i] of file i.
  std::vector<long> c(links.size(), 0);
  for (std::size_t i = 0; i + 1 < links.size(); ++i) {
    const Trajectory& a = links[i];
    const Trajectory& b = links[i + 1];
    if (std::abs(a.dt - b.dt) > options.dt_tolerance_s) {
      char msg[200];
      std::snprintf(msg, sizeof msg, "its time step (%g s) differs from %s's (%g s)", b.dt, a.source.c_str(), a.dt);
      throw InputError(b.source, 0, "time_s", msg);
    }
    double best = std::numeric_limits<double>::infinity();
    long best_lag = 0;
    const std::size_t need = std::min(a.size(), b.size()) / 2;
    for (long lag = -max_offset_rows; lag <= max_offset_rows; ++lag) {
      const auto [rms, n] = shifted_rms(a.v, b.vl, lag);
      if (n >= need && rms < best) {
        best = rms;
        best_lag = lag;
      }
    }
    if (!(best <= tolerance_mps)) {
      char msg[400];
      std::snprintf(msg, sizeof msg,
                    "its leader speed does not match the follower speed of %s at any offset within +-%d rows (best "
                    "RMS %.3g m/s > %.3g): the files are not consecutive links of one platoon, in platoon order",
                    a.source.c_str(), max_offset_rows, best, tolerance_mps);
      throw InputError(b.source, 0, "lead_speed_mps", msg);
    }
    c[i + 1] = c[i] + best_lag;
  }
  long lo = std::numeric_limits<long>::min(), hi = std::numeric_limits<long>::max();
  for (std::size_t i = 0; i < links.size(); ++i) {
    lo = std::max(lo, c[i]);
    hi = std::min(hi, c[i] + static_cast<long>(links[i].size()));
  }
  if (hi - lo < 3) throw InputError(files.front().string(), 0, "", "the chained files share fewer than 3 rows in time");
  PlatoonChain out;
  Platoon& p = out.platoon;
  for (std::size_t i = 0; i < links.size(); ++i) {
    p.source += (i ? "," : "") + links[i].source;
    out.first_row.push_back(static_cast<std::size_t>(lo - c[i]));
    out.file_rows.push_back(links[i].size());
  }
  p.dt = links[0].dt;
  const auto rows = static_cast<std::size_t>(hi - lo);
  const auto slice = [&](const std::vector<double>& x, std::size_t from) {
    return std::vector<double>(x.begin() + static_cast<std::ptrdiff_t>(from), x.begin() + static_cast<std::ptrdiff_t>(from + rows));
  };
  for (std::size_t k = 0; k < rows; ++k) p.t.push_back(static_cast<double>(k) * p.dt);
  p.speed.push_back(slice(links[0].vl, out.first_row[0]));
  for (std::size_t i = 0; i < links.size(); ++i) {
    p.speed.push_back(slice(links[i].v, out.first_row[i]));
    p.gap.push_back(slice(links[i].s, out.first_row[i]));
  }
  return out;
}

}  // namespace racer
