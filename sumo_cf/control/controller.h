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
// Free road (no leader within the look-ahead, which is at least the envelope's s_max): a car-following
// model has nothing to follow, and an ACC then runs its set-speed controller. So does racer:
//   a = clamp(free_road_gain (v_set - v), -decel, accel),  v_set = Vehicle.getAllowedSpeed
// (the lane's limit times the car's speedFactor, capped by the vType's maxSpeed), bounded by the
// vType's accel and decel; the model is not called. Its history keeps being pushed with a virtual
// leader at s_max driving at v_set, and when a leader appears the leader-change rule below rebases it.
// Leader changes (a cut-in, a cut-out, the car's own lane change, a merge; in SUMO each is one step):
// the window the model reads was recorded behind another vehicle. The rule: when the leader's id
// differs from the last step's, the older rows are rewritten as if the new leader had been there
// all along at its current speed: the follower's own past speeds stay (they are true), the leader's
// past speed becomes its current one, the past spacings are integrated backwards from the current
// one (HistoryBuffer::rebase_to_latest_leader). A memoryless model is unaffected; a window model
// sees a consistent, steady leader instead of a jump in spacing inside its window.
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
  bool free_road_rule = true;   // off: the model reads the virtual leader at s_max instead
  double free_road_gain = 0.4;  // 1/s: a typical ACC speed-control gain (reaches v_set in ~ 5-10 s)
  std::function<void(const std::string&)> warn;  // default: "racer-sumo: warning: ..." on stderr
};

// The free-road rule's speed after one step dt from speed v towards v_set (see above).
double free_road_speed(double v, double v_set, double accel_max, double decel_max, double gain, double dt);

class Controller {
 public:
  Controller(const CarFollowingModel& model, ControllerOptions options);

  // Starts controlling (or scripting) a vehicle that is in the network now.
  void add(SumoBackend& api, const std::string& id, Mode mode = Mode::kControlled);
  void remove(const std::string& id);  // e.g. it arrived; no SUMO call
  bool has(const std::string& id) const { return index_.count(id) != 0; }

  // A scripted vehicle's speed for the coming step; switch a vehicle between scripted and controlled.
  void set_scripted_speed(const std::string& id, double speed);
  void set_mode(const std::string& id, Mode mode);

  // One control step (call once per simulation step, before Simulation.step()).
  void step(SumoBackend& api);

  // The pure part of step(): given each vehicle's pushed history, one batched model call, the
  // guard and the integrator. Returns the commanded speeds (NaN = release). Exposed for tests.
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
  std::size_t free_road_steps() const { return free_road_steps_; }
  std::size_t leader_changes() const { return leader_changes_; }
  const ClampCounts& clamped() const { return clamped_; }
  // fallbacks, inference_calls, model_calls and the clamp counts and fraction, for a study's metrics.
  nlohmann::json metrics_json() const;
  const ControllerOptions& options() const { return options_; }

 private:
  std::unique_ptr<CarFollowingModel> model_;
  ControllerOptions options_;
  std::size_t h_;
  std::vector<ControlledVehicle> vehicles_;
  std::unordered_map<std::string, std::size_t> index_;
  std::size_t fallbacks_ = 0;
  std::size_t inference_calls_ = 0;
  std::size_t model_calls_ = 0;
  std::size_t free_road_steps_ = 0, leader_changes_ = 0;
  ClampCounts clamped_;
  // Scratch reused every step (no allocation in steady state).
  std::vector<ControlledVehicle*> batch_, free_;
  std::vector<CfState> windows_;
  std::vector<double> accel_, commanded_;
};

}  // namespace racer::sumo
