#include "data/dataset.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <stdexcept>

#include "common/error.h"
#include "common/text.h"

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

namespace {

// FNV-1a 64, fed least significant byte first so a fingerprint is the same on any machine.
struct Fnv {
  std::uint64_t h = kFnvOffset;
  void byte(unsigned b) {
    h ^= b & 0xffU;
    h *= kFnvPrime;
  }
  void feed(double x) {
    const auto bits = std::bit_cast<std::uint64_t>(x);
    for (int b = 0; b < 8; ++b) byte(static_cast<unsigned>(bits >> (8 * b)));
  }
  void feed(const std::string& text) {
    for (char c : text) byte(static_cast<unsigned char>(c));
    byte(0);
  }
  std::string hex() const {
    char buf[17];
    std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(h));
    return buf;
  }
};

// Rows [0, floor(f n)) and [floor(f n), n) of a file: the leave-runs-out train / validation cut.
constexpr double kLeaveRunsOutTrain = 0.9;

}  // namespace

std::string fingerprint(const Trajectory& trajectory) {
  // Over the IEEE bits of dt and every value (t, then vl, v, s).
  Fnv f;
  f.feed(trajectory.dt);
  for (const auto* series : {&trajectory.t, &trajectory.vl, &trajectory.v, &trajectory.s}) {
    for (double x : *series) f.feed(x);
  }
  return f.hex();
}

std::string to_string(SplitProtocol protocol) {
  return protocol == SplitProtocol::kPerFile ? "per-file" : "leave-runs-out";
}

std::size_t Runs::rows() const {
  std::size_t n = 0;
  for (const auto& f : files) n += f.size();
  return n;
}

DataSplit split_runs(const std::vector<Trajectory>& files, const std::vector<bool>& test_files, bool need_train,
                     const std::vector<bool>& val_files) {
  DataSplit split;
  const bool held_out = !test_files.empty();
  const bool validation_held_out = !val_files.empty();
  if (held_out && test_files.size() != files.size()) {
    throw std::invalid_argument("split_runs: one test flag per file");
  }
  if (validation_held_out && val_files.size() != files.size()) {
    throw std::invalid_argument("split_runs: one validation flag per file");
  }
  split.protocol = held_out ? SplitProtocol::kLeaveRunsOut : SplitProtocol::kPerFile;
  split.test_file = held_out ? test_files : std::vector<bool>(files.size(), false);
  split.val_file = validation_held_out ? val_files : std::vector<bool>(files.size(), false);
  if (held_out) {
    const auto tests = static_cast<std::size_t>(std::count(test_files.begin(), test_files.end(), true));
    if (tests == 0) throw InputError("", 0, "--test-files", "none of the data files is a test file");
    if (tests == files.size() && need_train) {
      throw InputError("", 0, "--test-files",
                       "every data file is a test file: leave at least one run to train and validate on");
    }
  }
  if (validation_held_out) {
    // Whole validation runs belong to leave-runs-out: inside the per-file split every file already
    // validates on its own rows 80-90 %.
    if (!held_out) throw InputError("", 0, "--val-files", "needs --test-files (validation runs are held out like test runs)");
    std::size_t vals = 0, trains = 0;
    for (std::size_t i = 0; i < files.size(); ++i) {
      if (val_files[i] && test_files[i]) {
        throw InputError(files[i].source, 0, "--val-files",
                         "is also a test file (--test-files): a run cannot both select the model and judge it");
      }
      vals += val_files[i] ? 1 : 0;
      trains += !val_files[i] && !test_files[i] ? 1 : 0;
    }
    if (vals == 0) throw InputError("", 0, "--val-files", "none of the data files is a validation file");
    if (trains == 0 && need_train) {
      throw InputError("", 0, "--val-files",
                       "every data file is a test or a validation file: leave at least one run to train on");
    }
  }
  for (std::size_t i = 0; i < files.size(); ++i) {
    const std::size_t n = files[i].size();
    if (split.test_file[i]) {
      split.test.push_back({i, 0, n});
      continue;
    }
    if (split.val_file[i]) {
      split.val.push_back({i, 0, n});
      continue;
    }
    if (validation_held_out) {
      split.train.push_back({i, 0, n});  // validation lives in its own runs: this one trains whole
      continue;
    }
    // Train fractions as chronological_split computes them (the reference's truncation).
    const SplitRows rows = held_out ? chronological_split(n, kLeaveRunsOutTrain, 1.0 - kLeaveRunsOutTrain)
                                    : chronological_split(n);
    split.train.push_back({i, 0, rows.train_end});
    split.val.push_back({i, rows.train_end, held_out ? n : rows.val_end});
    if (!held_out) split.test.push_back({i, rows.val_end, n});
  }
  return split;
}

std::string file_role(const DataSplit& split, std::size_t i) {
  if (split.test_file.at(i)) return "test";
  return i < split.val_file.size() && split.val_file[i] ? "validation" : "train";
}

Runs make_runs(std::vector<Trajectory> files, double accel_interval_s, const std::vector<bool>& test_files,
               bool need_train, const std::vector<bool>& val_files) {
  if (files.empty()) throw InputError("", 0, "data", "no data file given");
  Runs runs;
  const double dt = files.front().dt;
  for (const Trajectory& f : files) {
    // One model steps at one dt; the readers already hold each file to a uniform step.
    if (!(std::abs(f.dt - dt) <= 1e-3 * dt)) {
      throw InputError(f.source, 0, "",
                       "its time step " + std::to_string(f.dt) + " s differs from the " + std::to_string(dt) +
                           " s of " + files.front().source + ": runs of one model must share one time step");
    }
  }
  runs.k = target_steps(files.front(), accel_interval_s);
  for (const Trajectory& f : files) {
    if (target_steps(f, accel_interval_s) != runs.k) {
      throw std::logic_error("make_runs: equal time steps gave different target intervals");
    }
    runs.accel.push_back(target_acceleration(f, runs.k));
  }
  runs.split = split_runs(files, test_files, need_train, val_files);
  runs.files = std::move(files);
  return runs;
}

std::string fingerprint(const Runs& runs) {
  if (runs.files.size() == 1 && runs.split.protocol == SplitProtocol::kPerFile) return fingerprint(runs.files[0]);
  Fnv f;
  f.feed(to_string(runs.split.protocol));
  for (std::size_t i = 0; i < runs.files.size(); ++i) {
    f.feed(fingerprint(runs.files[i]));
    // "validation" only where validation runs are held out: older fingerprints stay as they were.
    f.feed(file_role(runs.split, i));
  }
  return f.hex();
}

std::string describe(const Runs& runs) {
  if (runs.files.size() == 1) return runs.files[0].source;
  const auto tests = std::count(runs.split.test_file.begin(), runs.split.test_file.end(), true);
  const auto vals = std::count(runs.split.val_file.begin(), runs.split.val_file.end(), true);
  std::string out = std::to_string(runs.files.size()) + " files";
  if (tests > 0) {
    out += " (" + std::to_string(tests) + " held out for test";
    if (vals > 0) out += ", " + std::to_string(vals) + " for validation";
    out += ")";
  }
  out += ": ";
  for (std::size_t i = 0; i < runs.files.size(); ++i) {
    if (i == 3 && runs.files.size() > 4) {
      out += ", ...";
      break;
    }
    out += (i ? ", " : "") + runs.files[i].source;
  }
  return out;
}

}  // namespace racer
