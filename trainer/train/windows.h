#pragma once
// From runs (one or several files) to the network's training examples, with the reference's
// protocol (../shared/reference/README.md): target a_t = (v_{t+k} - v_t)/(k dt), rows split per
// file (data/dataset.h: 80/10/10 in time order, or whole files held out), a window belongs to a
// split only if every row it touches lies inside one span of it, and the z-score statistics come
// from the TRAIN rows only (so nothing about val/test leaks into the model).
//
// A window ending at row t holds history_length() states t-h+1 .. t, oldest first, each
// [s, v, vl, r] in physical units; X_phy is (v, s, r) at t. The network normalises internally with
// the statistics stored in its NetSpec, so input derivatives come out in physical units.
#include <cstddef>
#include <span>
#include <vector>

#include "data/dataset.h"
#include "data/trajectory.h"
#include "models/net_spec.h"
#include <functional>
#include "train/net_loss.h"

namespace racer {

// Sets spec's seq/phy mean and population standard deviation (numpy's std, as the reference) over
// the train rows of every file together (runs.split.train), and for a change-reading spec the
// statistics of the per-step changes, taken inside each span only (never across a file boundary).
// InputError naming the feature if one is constant there (it cannot be z-scored). Rows of other
// spans, held-out test files above all, are never read.
void fit_normalisation(const Runs& runs, NetSpec& spec);
// One file's rows [0, train_end).
void fit_normalisation(const Trajectory& trajectory, std::size_t train_end, NetSpec& spec);

// A physical law's acceleration at the state (s, v, r): PINN's physics target (its ACC law, or the
// paper's OVRV), models/acc.h and models/ovrv.h.
using PhysicsTarget = std::function<double(double s, double v, double r)>;

// All windows ending at `ends` of one file, in that order. target = a[t]; target_physics = `physics`
// at the state of row t (PINN's physics target), left empty when physics is null.
NetBatch make_windows(const Trajectory& trajectory, const std::vector<double>& a,
                      const std::vector<std::size_t>& ends, const NetSpec& spec, const PhysicsTarget* physics);

// The rows `rows` of `all`, in that order (one mini-batch).
NetBatch gather_rows(const NetBatch& all, std::span<const std::size_t> rows);
// The same into `out`, reusing its storage (the trainer's per-thread batch buffers).
void gather_rows_into(const NetBatch& all, std::span<const std::size_t> rows, NetBatch& out);

// Where a window ends: row `row` of file `file` (its rows are row - history + 1 .. row, all of that
// file, and its target reaches row + k, of the same file).
struct WindowEnd {
  std::size_t file = 0, row = 0;
  bool operator==(const WindowEnd&) const = default;
};

struct SplitWindows {
  std::vector<WindowEnd> ends;  // where each window ends
  NetBatch batch;               // the windows, in `ends` order (spans in file order, rows in time order)
};

struct TrainingData {
  SplitWindows train, val, test;
};

// The windows of every span of a split: window_ends() inside each span (so a window never crosses
// a file boundary), with the window length spec.history_length(). InputError naming the file if a
// span holds no complete window (the file is too short for the protocol).
SplitWindows split_windows(const Runs& runs, const std::vector<RowSpan>& spans, const char* split_name,
                           const NetSpec& spec, const PhysicsTarget* physics);

// The whole preparation: normalisation (written into `spec`, from the train rows only) and the
// windows of each split.
TrainingData prepare_training_data(const Runs& runs, NetSpec& spec, const PhysicsTarget* physics);
// One file, split 80/10/10.
TrainingData prepare_training_data(const Trajectory& trajectory, double accel_interval_s, NetSpec& spec,
                                   const PhysicsTarget* physics);

}  // namespace racer
