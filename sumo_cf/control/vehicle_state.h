#pragma once
// What the controller keeps per controlled vehicle: the last states (for LSTM windows) and whether
// racer or SUMO drives it.
#include <cstddef>
#include <limits>
#include <string>
#include <vector>

#include "eval/envelope.h"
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
  kHandedOver,  // --safety sumo: outside the model's envelope; SUMO's model of its vType drives until
                // the envelope policy takes it back (eval/envelope.h, HandoverLatch)
  kReleased,    // handed back to SUMO's own model for good after a non-finite model output
};

// The trace's mode column (study/trace.h): 0 scripted, 1 controlled, 2 released, 4 handed over.
inline int trace_mode(Mode m) {
  switch (m) {
    case Mode::kScripted: return 0;
    case Mode::kControlled: return 1;
    case Mode::kReleased: return 2;
    case Mode::kHandedOver: return 4;
  }
  return 3;
}

struct ControlledVehicle {
  std::string id;
  double min_gap = 0.0;  // the vType's; added back to getLeader's gap
  std::string own_type;  // the vType it was inserted with (SUMO's model of it drives after a hand-over)
  HistoryBuffer history;
  Mode mode = Mode::kControlled;
  HandoverLatch latch;           // the envelope policy's hysteresis
  bool check_command = false;    // a model command was issued last step: compare it with what SUMO did
  bool take_back_pending = false;  // set_mode() moved it off kHandedOver: restore the guard next step
  double scripted_speed = 0.0;
  // Last reading and command (for recording).
  CfState state;
  bool in_zone = false;  // a lower speed limit ahead applies: zone_state is its virtual leader
  CfState zone_state;
  bool has_leader = false;
  std::string leader;
  double accel = 0.0;          // model output (after the guard) at the last step; NaN if released then
  double commanded_speed = 0.0;
  double speed_cap = std::numeric_limits<double>::infinity();  // the ACC set speed (lane limit)
};

}  // namespace racer::sumo
