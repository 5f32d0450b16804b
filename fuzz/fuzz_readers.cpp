// libFuzzer target for the trajectory CSV readers (data/readers.h: pair, platoon3, OpenACC, through
// the tokenizer of data/csv_table.h): any byte string is read as the text of a data file, as the
// platoon and as each of the first links. The contract under test: a file is either read into data
// that keeps every promise of readers.h (at least 3 rows, strictly increasing uniform time, finite
// values, speeds and spacings in range, one value per row and vehicle) or rejected with an
// InputError; any other exception, a broken promise, a crash, a sanitizer report, a leak or a hang
// is a bug.
//   fuzz_readers -max_total_time=60 CORPUS_DIR fuzz/seeds/readers
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <vector>

#include "common/error.h"
#include "data/readers.h"

namespace {

// A broken promise is a bug like a crash: abort, so libFuzzer keeps the input.
void require(bool ok) {
  if (!ok) std::abort();
}

void check_series(const std::vector<double>& t, const std::vector<double>& x, double lo, double hi, bool lo_open) {
  require(x.size() == t.size());
  for (double v : x) require(std::isfinite(v) && (lo_open ? v > lo : v >= lo) && v <= hi);
}

void check_time(const std::vector<double>& t, double dt, const racer::ReadOptions& o) {
  require(t.size() >= 3);
  require(std::isfinite(dt) && dt > 0);
  const double first = t[1] - t[0];
  for (std::size_t k = 0; k < t.size(); ++k) {
    require(std::isfinite(t[k]));
    if (k == 0) continue;
    require(t[k] > t[k - 1]);
    require(std::abs((t[k] - t[k - 1]) - first) <= o.dt_tolerance_s);
  }
}

void check(const racer::Platoon& p, const racer::ReadOptions& o) {
  check_time(p.t, p.dt, o);
  require(p.followers() >= 1 && p.speed.size() == p.followers() + 1);
  for (const auto& v : p.speed) check_series(p.t, v, 0.0, o.max_speed_mps, false);
  for (const auto& s : p.gap) check_series(p.t, s, o.min_spacing_m, o.max_spacing_m, true);
}

void check(const racer::Trajectory& tr, const racer::ReadOptions& o) {
  check_time(tr.t, tr.dt, o);
  check_series(tr.t, tr.vl, 0.0, o.max_speed_mps, false);
  check_series(tr.t, tr.v, 0.0, o.max_speed_mps, false);
  check_series(tr.t, tr.s, o.min_spacing_m, o.max_spacing_m, true);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  racer::ReadOptions options;
  // The swapped-columns check rejects most mutated data: half the inputs read without it, so the
  // fuzzer also reaches what comes after it.
  options.check_kinematics = size % 2 == 0;
  try {
    check(racer::parse_platoon_text(text, "fuzz-input.csv", options), options);
  } catch (const racer::InputError&) {
    // Rejected with a message: the expected outcome for a bad file.
  }
  for (int link = 0; link < 3; ++link) {
    try {
      check(racer::parse_trajectory_text(text, "fuzz-input.csv", options, link), options);
    } catch (const racer::InputError&) {
    }
  }
  return 0;
}
