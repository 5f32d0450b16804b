#pragma once
// From a trajectory to what models learn from and are judged on: the acceleration target, the
// chronological split and the windows. The protocol is the PyTorch reference's
// (../shared/reference/README.md) so our numbers compare one to one with it:
//   a_t = (v_{t+k} - v_t) / (k dt); rows split 80/10/10 in time order; a window ending at row t
//   belongs to a split only if every row it touches (t-L+1 .. t+k) lies inside the split.
#include <cstddef>
#include <string>
#include <vector>

#include "data/trajectory.h"

namespace racer {

// The target interval in rows: interval_s / dt, which must be a positive whole number of steps.
int target_steps(const Trajectory& trajectory, double interval_s);

// a[t] for t < n - k; NaN for the last k rows (no future speed).
std::vector<double> target_acceleration(const Trajectory& trajectory, int k);

struct SplitRows {
  std::size_t n = 0;
  std::size_t train_end = 0;  // train rows [0, train_end)
  std::size_t val_end = 0;    // validation rows [train_end, val_end); test rows [val_end, n)
};
// train_end = floor(f_train n), val_end = floor((f_train + f_val) n), as the reference does.
SplitRows chronological_split(std::size_t n, double f_train = 0.8, double f_val = 0.1);

// Window end rows t in [lo, hi) with t-L+1 >= lo, t+k < hi and a finite target a[t].
std::vector<std::size_t> window_ends(const std::vector<double>& a, std::size_t lo, std::size_t hi, int L, int k);

// A short, stable fingerprint of the data (FNV-1a over the values), stored with trained models.
std::string fingerprint(const Trajectory& trajectory);

// ---- Several runs of one car ----
// A model of a car learns from all its runs (files) at once. Every window, closed loop, rollout and
// calibration span lies inside ONE file: a span is rows [lo, hi) of files[file], and nothing ever
// reads across a file boundary (the end of one run is no history of the next).
struct RowSpan {
  std::size_t file = 0;
  std::size_t lo = 0, hi = 0;  // rows [lo, hi) of that file
  std::size_t size() const { return hi - lo; }
};

// The two protocols. kPerFile: every file is split 80/10/10 in time order (chronological_split),
// today's protocol file by file. kLeaveRunsOut: the test files are held out whole (every row is
// test, and none of them reaches training, validation or the normalisation); every other file
// trains on its first 90 % and validates on the rest, in time order, unless validation files are
// held out too: then those validate whole (every row, each its own closed loop, never training or
// normalisation) and every other non-test file trains on all its rows, so the model is selected on
// runs it never trained on, as it is judged on runs it never saw.
enum class SplitProtocol { kPerFile, kLeaveRunsOut };
std::string to_string(SplitProtocol protocol);  // "per-file" | "leave-runs-out"

struct DataSplit {
  SplitProtocol protocol = SplitProtocol::kPerFile;
  std::vector<bool> test_file;  // per file: held out (kLeaveRunsOut only; all false for kPerFile)
  std::vector<bool> val_file;   // per file: validates whole (kLeaveRunsOut with validation files only)
  // At most one span per file in each, in file order; a file with no rows in a split has none.
  std::vector<RowSpan> train, val, test;
};

// What file i is in a split: "test", "validation" (a whole validation run) or "train" (a file that
// trains, and under the per-file and the 90/10 protocols validates on its own later rows too).
std::string file_role(const DataSplit& split, std::size_t i);

// Several runs with their targets and their split: what train, calibrate, evaluate and compare read.
struct Runs {
  std::vector<Trajectory> files;
  int k = 1;                               // the target interval in rows, the same for every file
  std::vector<std::vector<double>> accel;  // per file: target_acceleration(files[i], k)
  DataSplit split;

  double dt() const { return files.front().dt; }
  std::size_t rows() const;                // over all files
  const Trajectory& file(const RowSpan& span) const { return files[span.file]; }
};

// The split of a protocol. test_files (one flag per file) must hold out at least one file and,
// with need_train, leave at least one to train on (InputError otherwise); empty means kPerFile.
// val_files (one flag per file, empty = none) needs test_files, must flag at least one file and no
// test file, and with need_train leave a file that is neither (InputError naming the file or option).
DataSplit split_runs(const std::vector<Trajectory>& files, const std::vector<bool>& test_files, bool need_train = true,
                     const std::vector<bool>& val_files = {});

// Targets and split for `files` (at least one): every file must have the first file's time step
// (InputError naming the file that differs: a model steps at one dt) and room for the target
// interval. test_files, need_train and val_files as for split_runs.
Runs make_runs(std::vector<Trajectory> files, double accel_interval_s, const std::vector<bool>& test_files = {},
               bool need_train = true, const std::vector<bool>& val_files = {});

// The fingerprint of the runs AND their split (which rows train, which test). For one file split
// per file it is fingerprint(file), so model files made before several runs existed still match.
std::string fingerprint(const Runs& runs);

// A one-line description of the data for logs and reports: the file itself for one file, else
// "N files (M held out for test, V for validation): first, ..." .
std::string describe(const Runs& runs);

}  // namespace racer
