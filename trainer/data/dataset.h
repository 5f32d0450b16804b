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

}  // namespace racer
