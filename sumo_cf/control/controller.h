#pragma once
// Drives chosen SUMO vehicles with a CarFollowingModel, one step at a time:
//   read every vehicle (speed, leader, gap) -> push its history -> ONE batched inference call for
//   all controlled vehicles -> v' = max(0, v + a dt) through racer::integrate_step (kSumoEuler, the
//   offline evaluator's SUMO mode) -> Vehicle.setSpeed(v') with speed mode 0.
// SUMO applies a setSpeed during the NEXT simulation step (measured on 1.15), which is exactly the
// Euler update "choose a at state k, move to k+1"; so offline rollouts and SUMO agree step for step.
//
// Leader and gap: getLeader(id, look-ahead) returns the gap minus the follower's minGap; we add the
// vType's minGap back to get the bumper-to-bumper spacing the models were trained on.
// Speed limit: the commanded speed is capped at the lane's limit (cap_at_speed_limit), and a lower
// limit ahead is seen as a virtual leader (SpeedZone).
// Free road (no leader within the look-ahead): the model sees a virtual leader at the envelope's
// s_max driving at the vehicle's allowed speed (the lane's limit), i.e. "far ahead, road clear";
// a well-trained model then converges to the limit instead of seeing an input it never saw.
// Recurrent models (the streaming racer-s) carry a state per vehicle: it is started from the
// vehicle's history window (the warm-up, CarFollowingModel::start_states) at its first controlled
// step, the same rows the offline evaluator's warm-up gives it, and from then on each step reads
// only the current state and advances the state past it; so a vehicle's trajectory is the
// evaluator's step for step (tests/sumo/test_parity.cpp). The advance is not needed until the
// next step, so it runs on a background thread while SUMO moves the vehicles
// (overlap_state_advance). A vehicle that stops being controlled (scripted, released) keeps no
// state: it starts afresh when it is controlled again. At a LEADER CHANGE the state simply carries
// on: like the window of a window model, it has read the old leader's states and sees the new
// spacing and relative speed from the current step on; restart_state() is the hook for a policy
// that instead rebases the history and starts the state from it.
// Safety: a non-finite model output releases the vehicle to SUMO's own model (setSpeed -1, speed
// mode 31) for the rest of the run and logs a warning; the run continues. It stays released: a
// model that produced NaN/inf once is outside its domain, and flipping control back and forth would
// add jerks no real vehicle has.
#include <functional>
#include <memory>
#include <span>
#include <string>
#include <unordered_map>
#include <vector>

#include "common/worker_pool.h"
#include "control/envelope.h"
#include "control/vehicle_state.h"
#include "models/car_following_model.h"
#include "sim/backend.h"

namespace racer::sumo {

// A lower speed limit ahead (the bottleneck's slow section). Models know nothing of speed limits,
// so a vehicle on `approach_edge` that is faster than `limit` sees a virtual leader standing at the
// end of that edge and driving at `limit` whenever it is closer than its real leader: it slows down
// before the section like a driver who sees the sign. (For LSTM models the window's earlier states
// keep the real leader; only the current state is replaced.)
struct SpeedZone {
  std::string approach_edge;
  double approach_edge_length = 0.0;
  double limit = 0.0;
};

struct ControllerOptions {
  double dt = 0.1;
  Envelope envelope;
  double lookahead_m = 200.0;  // raised to at least envelope.s_max; on a ring pass >= its length
  std::vector<SpeedZone> zones;
  // An ACC is gap control under a set speed: the commanded speed never exceeds the lane's limit
  // (Vehicle.getAllowedSpeed). Without it a model fed a clamped "far" spacing can keep
  // accelerating (a linear law at s = 150 m wants 120 m/s).
  bool cap_at_speed_limit = true;
  std::function<void(const std::string&)> warn;  // default: "racer-sumo: warning: ..." on stderr
  // Threads one batched model call may use (CarFollowingModel::set_threads; the network splits
  // large batches of vehicles over them).
  int threads = 1;
  // Recurrent models: advance the states on a background thread while SUMO steps (the results
  // are the same either way; off runs the advance inside step()).
  bool overlap_state_advance = true;
};

class Controller {
 public:
  Controller(const CarFollowingModel& model, ControllerOptions options);
  ~Controller();
  Controller(const Controller&) = delete;
  Controller& operator=(const Controller&) = delete;

  // Starts controlling (or scripting) a vehicle that is in the network now.
  void add(SumoBackend& api, const std::string& id, Mode mode = Mode::kControlled);
  void remove(const std::string& id);  // e.g. it arrived; no SUMO call
  bool has(const std::string& id) const { return index_.count(id) != 0; }

  // A scripted vehicle's speed for the coming step; switch a vehicle between scripted and controlled.
  void set_scripted_speed(const std::string& id, double speed);
  void set_mode(const std::string& id, Mode mode);
  // Recurrent models: start the vehicle's state again from its history window at its next
  // controlled step instead of carrying it on (e.g. after a leader change, once the caller has
  // rebased the vehicle's history). A no-op for models without a state.
  void restart_state(const std::string& id);

  // One control step (call once per simulation step, before Simulation.step()).
  void step(SumoBackend& api);

  // The pure part of step(): given each vehicle's pushed history, one batched model call, the
  // guard and the integrator. Returns the commanded speeds (NaN = release). Exposed for tests.
  // For a recurrent model it also starts the states that need it and launches their advance.
  void compute(std::span<ControlledVehicle* const> vehicles, std::span<double> commanded);

  const std::vector<ControlledVehicle>& vehicles() const { return vehicles_; }
  const ControlledVehicle& vehicle(const std::string& id) const;
  std::size_t fallbacks() const { return fallbacks_; }
  std::size_t inference_calls() const { return inference_calls_; }
  // Vehicle-steps the model was asked for, and how many of those with a real leader had their
  // current state clamped into the envelope (per coordinate, and in any coordinate).
  struct ClampCounts {
    std::size_t s = 0, v = 0, r = 0, any = 0;
  };
  std::size_t model_calls() const { return model_calls_; }
  const ClampCounts& clamped() const { return clamped_; }
  // Wall-clock seconds step() spent, summed over the run: reading the vehicles from SUMO (speeds,
  // leaders, limits), the model (the batched call and, for a recurrent model, waiting for the last
  // step's advance), and commanding the speeds. What bench_sumo reports per vehicle and step.
  struct StepSeconds {
    double read = 0, model = 0, command = 0;
  };
  const StepSeconds& step_seconds() const { return step_seconds_; }
  // fallbacks, inference_calls, model_calls and the clamp counts and fraction, for a study's metrics.
  nlohmann::json metrics_json() const;
  const ControllerOptions& options() const { return options_; }
  // Waits for the recurrent states' advance launched by the last step (every member that reads
  // or changes vehicles does this first; callers reading vehicles()' states call it too).
  void finish_state_advance();

 private:
  // Recurrent models: starts the batch's new states, the accelerations into accel_, then the advance.
  void compute_recurrent(std::span<ControlledVehicle* const> vehicles);

  std::unique_ptr<CarFollowingModel> model_;
  // Recurrent models with overlap_state_advance: the copy that advances the states beside the
  // simulation, on its one background thread (a second thread there would only compete with SUMO's).
  std::unique_ptr<CarFollowingModel> advance_model_;
  ControllerOptions options_;
  std::size_t h_;
  std::vector<ControlledVehicle> vehicles_;
  std::unordered_map<std::string, std::size_t> index_;
  std::size_t fallbacks_ = 0;
  std::size_t inference_calls_ = 0;
  std::size_t model_calls_ = 0;
  ClampCounts clamped_;
  StepSeconds step_seconds_;
  // Scratch reused every step (no allocation in steady state).
  std::vector<ControlledVehicle*> batch_;
  std::vector<CfState> windows_;
  std::vector<double> accel_, commanded_;
  // Recurrent models: the batch's (clamped) current states and state pointers, the windows of the
  // states to start, and the thread that advances the states between steps.
  std::vector<CfState> current_;
  std::vector<double*> states_, start_states_;
  std::vector<const double*> read_states_;
  AsyncWorker advance_;
};

}  // namespace racer::sumo
