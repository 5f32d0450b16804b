#pragma once
// From a trajectory to the network's training examples, with the reference's protocol
// (../shared/reference/README.md): target a_t = (v_{t+k} - v_t)/(k dt), rows split 80/10/10 in
// time order, a window belongs to a split only if every row it touches lies inside it, and the
// z-score statistics come from the TRAIN rows only (so nothing about val/test leaks into the model).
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
#include "models/ovrv.h"
#include "train/net_loss.h"

namespace racer {

// Sets spec's seq/phy mean and population standard deviation (numpy's std, as the reference) over
// rows [0, train_end). InputError naming the feature if one is constant there (it cannot be z-scored).
void fit_normalisation(const Trajectory& trajectory, std::size_t train_end, NetSpec& spec);

// All windows ending at `ends`, in that order. target = a[t]; target_ovrv = the OVRV law with
// `ovrv` at the state of row t (PINN's physics target), left empty when ovrv is null.
NetBatch make_windows(const Trajectory& trajectory, const std::vector<double>& a,
                      const std::vector<std::size_t>& ends, const NetSpec& spec, const OvrvParams* ovrv);

// The rows `rows` of `all`, in that order (one mini-batch).
NetBatch gather_rows(const NetBatch& all, std::span<const std::size_t> rows);
// The same into `out`, reusing its storage (the trainer's per-thread batch buffers).
void gather_rows_into(const NetBatch& all, std::span<const std::size_t> rows, NetBatch& out);

struct SplitWindows {
  std::vector<std::size_t> ends;  // the trajectory row each window ends at
  NetBatch batch;                 // the windows, in `ends` order
};

struct TrainingData {
  int k = 1;                   // target interval in rows
  SplitRows split;
  std::vector<double> accel;   // the target for every row (NaN where undefined)
  SplitWindows train, val, test;
};

// The whole preparation: target, split, normalisation (written into `spec`) and the windows of
// each split, with the window length spec.history_length(). InputError if a split has no window.
TrainingData prepare_training_data(const Trajectory& trajectory, double accel_interval_s, NetSpec& spec,
                                   const OvrvParams* ovrv);

}  // namespace racer
