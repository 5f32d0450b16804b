#pragma once
// What the controller keeps per controlled vehicle: the last states (for LSTM windows) and whether
// racer or SUMO drives it.
#include <cstddef>
#include <limits>
#include <string>
#include <vector>

#include "models/car_following_model.h"

namespace racer::sumo {

// Fixed-capacity ring of the last `capacity` states. Before it is full the window is padded at the
// front with the oldest state seen, i.e. the vehicle is assumed to have been in its first observed
// state for as long as the model looks back (the natural choice for vehicles inserted in steady
// state; the platoon studies start control only after a warm-up that fills the buffer anyway).
class HistoryBuffer {
 public:
  explicit HistoryBuffer(std::size_t capacity = 1) : states_(capacity) {}
  std::size_t capacity() const { return states_.size(); }
  std::size_t size() const { return count_ < states_.size() ? count_ : states_.size(); }
  void push(const CfState& x) {
    states_[next_] = x;
    next_ = (next_ + 1) % states_.size();
    ++count_;
  }
  // Writes capacity() states, oldest first, to out. Requires size() >= 1.
  void window(CfState* out) const {
    const std::size_t n = states_.size();
    const std::size_t have = size();
    const std::size_t oldest = count_ >= n ? next_ : 0;
    for (std::size_t i = 0; i < n; ++i) {
      const std::size_t back = n - 1 - i;  // steps before the newest
      out[i] = back < have ? states_[(oldest + have - 1 - back) % n] : states_[oldest];
    }
  }
  const CfState& latest() const { return states_[(next_ + states_.size() - 1) % states_.size()]; }

 private:
  std::vector<CfState> states_;
  std::size_t next_ = 0;
  std::size_t count_ = 0;
};

enum class Mode {
  kScripted,    // the caller sets its speed (a warm-up, or a replayed real follower)
  kControlled,  // racer's model drives it
  kReleased,    // handed back to SUMO's own model after a non-finite model output
};

struct ControlledVehicle {
  std::string id;
  double min_gap = 0.0;  // the vType's; added back to getLeader's gap
  HistoryBuffer history;
  Mode mode = Mode::kControlled;
  double scripted_speed = 0.0;
  // Last reading and command (for recording).
  CfState state;
  bool has_leader = false;
  std::string leader;
  double accel = 0.0;          // model output (after the guard) at the last step; NaN if released then
  double commanded_speed = 0.0;
  double speed_cap = std::numeric_limits<double>::infinity();  // the ACC set speed (lane limit)
  // Recurrent models (CarFollowingModel::recurrent()): the state carried from step to step, and
  // whether it has been started (from `history`'s window) since the vehicle was last controlled.
  std::vector<double> recurrent;
  bool recurrent_started = false;
};

}  // namespace racer::sumo
