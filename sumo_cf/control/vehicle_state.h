#pragma once
// What the controller keeps per controlled vehicle: the last states (for LSTM windows) and whether
// racer or SUMO drives it.
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <string>
#include <vector>

#include "eval/envelope.h"
#include "models/car_following_model.h"
#include "sim/backend.h"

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

  // The leader-change rule (see controller.h): after the current state with a NEW leader was
  // pushed, the older rows are rewritten as if that leader had been there all along, driving at its
  // current speed. The follower's own past speeds stay; the leader's past speed becomes its current
  // one; the past spacings follow backwards from the current one by the update the controller
  // integrates with (SUMO's Euler: s_k = s_{k+1} - (vl - v_{k+1}) dt), never below min_gap_m.
  void rebase_to_latest_leader(double dt, double min_gap_m = 0.1) {
    const std::size_t n = states_.size(), have = size();
    if (have < 2) return;
    const CfState now = latest();
    std::size_t newer = (next_ + n - 1) % n;
    for (std::size_t back = 1; back < have; ++back) {
      const std::size_t k = (next_ + n - 1 - back) % n;
      states_[k].vl = now.vl;
      states_[k].s = std::max(min_gap_m, states_[newer].s - (now.vl - states_[newer].v) * dt);
      newer = k;
    }
  }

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

// Who drove a vehicle-step whose command racer issued (Controller::DriverCounts): the model with
// its learned part in authority, the model's own physics, or the free-road rule. (Whether SUMO's
// safe speed then changed the command is known only at the next step.)
// kSignal: racer's command, capped by racer itself at a light that says stop
// (Controller::signal_speed_cap).
enum class Driver : unsigned char { kLearned, kOwnPhysics, kFreeRoad, kSignal };

// Per-vehicle totals over the steps racer drove it (the per-vehicle summary of `racer-sumo run`).
struct ControlledStats {
  std::size_t steps = 0;           // control steps (model or free-road rule)
  std::size_t free_road_steps = 0; // no leader within the look-ahead: the free-road rule drove
  std::size_t leader_changes = 0;  // the leader differed from the previous step's (cut-in, cut-out, lane change, merge)
  std::size_t hard_brakes = 0;     // onsets of a realised deceleration harder than kHardBrakeMps2
  double min_gap_m = std::numeric_limits<double>::infinity();
  double min_ttc_s = std::numeric_limits<double>::infinity();
  double min_accel_mps2 = std::numeric_limits<double>::infinity();  // realised, (v_k - v_{k-1}) / dt
  double first_time_s = -1.0, last_time_s = -1.0;
  bool braking_hard = false;
};

// "Hard braking" as naturalistic-driving studies count it: about 0.3 g.
inline constexpr double kHardBrakeMps2 = 3.0;

// The trace's mode column (measure/trace.h): 0 scripted, 1 controlled, 2 released, 4 handed over.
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
  // What the batched model call reads and writes every step (Controller::compute) comes first and
  // together: at N = 1000 every cache line a vehicle's step touches is a likely miss.
  CfState state;       // the last reading
  CfState zone_state;  // in_zone: the virtual leader of the lower speed limit ahead
  double accel = 0.0;  // model output (after the guard) at the last step; NaN if released then
  double speed_cap = std::numeric_limits<double>::infinity();  // the ACC set speed (lane limit)
  // The lane's limit for the car (getAllowedSpeed), read every step: the set-speed rule's v_set
  // (infinite until read: no speed to hold, only the vType's accel bounds the command).
  double road_set_speed = std::numeric_limits<double>::infinity();
  // Recurrent models (CarFollowingModel::recurrent()): the state carried from step to step, and
  // whether it has been started (from `history`'s window) since the model last took over (controller.h).
  std::vector<double> recurrent;
  bool recurrent_started = false;
  bool has_leader = false;
  bool in_zone = false;  // a lower speed limit ahead applies: zone_state is its virtual leader
  HistoryBuffer history;

  std::string id;
  double min_gap = 0.0;  // the vType's; added back to getLeader's gap
  std::string own_type;  // the vType it was inserted with (SUMO's model of it drives after a hand-over)
  Mode mode = Mode::kControlled;
  HandoverLatch latch;           // the envelope policy's hysteresis
  bool check_command = false;    // a model command was issued last step: compare it with what SUMO did
  Driver driver = Driver::kFreeRoad;  // who gave the last issued command (counted once its outcome is known)
  bool take_back_pending = false;
  bool guarded_handover = false;  // handed over with the guard kept (the gap is below the model's)  // set_mode() moved it off kHandedOver: restore the guard next step
  double scripted_speed = 0.0;
  std::string leader;
  double commanded_speed = 0.0;  // the last command (for recording)
  double last_speed = 0.0;       // the speed read at the previous control step
  std::size_t leader_slot = static_cast<std::size_t>(-1);  // the leader's slot in its controller, if it drives it
  bool leader_changed = false;  // this step's leader is not the last step's (the window was rebased)
  bool free_road = false;       // no leader within the look-ahead this step (free-road rule)
  double accel_max = 2.6, decel_max = 4.5;  // the vType's, read when control starts (free-road bounds)
  ControlledStats stats;
  // For the cause of an intervention (Controller::InterventionCause): the lane at the last reading,
  // and the simulation times of the first reading, of its last lane change on an edge and of its
  // last cut-in (a new, closer leader).
  std::string lane;
  double added_at = -1.0;
  double lane_changed_at = -std::numeric_limits<double>::infinity();
  double cut_in_at = -std::numeric_limits<double>::infinity();
  // The next traffic light at the last reading (a red one passed since is a violation).
  SignalReading signal;
};

}  // namespace racer::sumo
