#pragma once
// The one interface every car-following model implements, physical or learned. Evaluators,
// reports and the SUMO controller take any CarFollowingModel, so a new model is one class plus its
// registration in the model file (runtime/model_file.h) and nothing else changes.
// In the spirit of SUMO's MSCFModel_* family: one small class per model.
#include <memory>
#include <span>
#include <stdexcept>
#include <string>

#include <limits>

#include <nlohmann/json.hpp>

namespace racer {

// The follower's physical state at one instant. The relative speed is derived, never stored, so
// it cannot disagree with the speeds.
struct CfState {
  double s = 0.0;   // spacing (bumper to bumper), m
  double v = 0.0;   // follower speed, m/s
  double vl = 0.0;  // leader speed, m/s
  // The ACC's set speed at that instant, a setting of its driver, not a property of the car: NaN
  // (offline, on the data) means the model's own calibrated one; the SUMO controller sets the
  // road's desired speed here (--set-speed road); +inf: none binds (the equilibrium analyses). Only
  // a model with a set speed reads it (the ACC law, and through it every blend and racer-phys); it
  // moves no s, v or r derivative.
  double set_speed = std::numeric_limits<double>::quiet_NaN();
  double r() const { return vl - v; }
};

class CarFollowingModel {
 public:
  virtual ~CarFollowingModel() = default;

  // Registered kind in the model file: "ovrv", "idm", "gipps", "nn", "pinn", "racer", ...
  virtual std::string kind() const = 0;

  // How many states (the current one included) acceleration() reads. 1 for memoryless laws.
  virtual int history_length() const { return 1; }

  // history: oldest first, the current state last; exactly history_length() entries.
  virtual double acceleration(std::span<const CfState> history) const = 0;

  // Batched form for many vehicles (the SUMO controller makes one call per step).
  // histories holds out.size() consecutive blocks of history_length() states each.
  virtual void acceleration_batch(std::span<const CfState> histories, std::span<double> out) const {
    const std::size_t h = static_cast<std::size_t>(history_length());
    for (std::size_t i = 0; i < out.size(); ++i) out[i] = acceleration(histories.subspan(i * h, h));
  }

  // Recurrent models (the streaming network, kind "racer-s") carry a state per vehicle from one
  // step to the next instead of re-reading a window: the acceleration at a step depends on the
  // vehicle's current state and on its recurrent state, which summarises every earlier state the
  // vehicle was stepped through. The caller keeps one state per vehicle (recurrent_size() doubles,
  // opaque) and drives it with three batched calls; each vehicle's results depend only on its own
  // inputs and state, bit for bit:
  //   start_states(windows, states): each vehicle's state from its window of history_length()
  //     states (laid out as acceleration_batch reads them), i.e. the warm-up: the state after
  //     reading the window's rows before its last (current) one;
  //   step_accelerations(current, states, out): the accelerations at each vehicle's current state
  //     from its state, which it only reads; right after start_states this is exactly
  //     acceleration_batch of the same windows;
  //   advance_states(current, states): moves each state past its vehicle's current state, which is
  //     what the next step's step_accelerations reads.
  // A zeroed buffer is the empty history for advance_states (it reads the state it moves on), but
  // step_accelerations must read a state that start_states or advance_states wrote: a state may
  // hold values derived from the rest of it (the network keeps the part of its head that depends
  // on the state alone), which zeros do not make consistent.
  // Advancing is a call of its own because only the next step needs it: a caller may run it while
  // the simulation moves on (the SUMO controller does). Models without a state (recurrent_size()
  // == 0) throw std::logic_error from these.
  virtual std::size_t recurrent_size() const { return 0; }
  bool recurrent() const { return recurrent_size() > 0; }
  virtual void start_states(std::span<const CfState> /*windows*/, std::span<double* const> /*states*/) const {
    throw std::logic_error(kind() + " has no recurrent state");
  }
  virtual void step_accelerations(std::span<const CfState> /*current*/, std::span<const double* const> /*states*/,
                                  std::span<double> /*out*/) const {
    throw std::logic_error(kind() + " has no recurrent state");
  }
  virtual void advance_states(std::span<const CfState> /*current*/, std::span<double* const> /*states*/) const {
    throw std::logic_error(kind() + " has no recurrent state");
  }

  // Where the model's own physics drives. A model that is defined_everywhere() has a calibrated
  // physical law for every state: a physical law itself, or a learned model blended with its car's
  // physics by the distance to its training support (models/support_blend.h). A caller then feeds
  // it the state the car is really in (it clamps what its learned part reads itself) and never
  // hands the car to something else because the state is unfamiliar. A model that is not (a bare
  // network of an older file) needs the caller's training-envelope policy (eval/envelope.h).
  virtual bool defined_everywhere() const { return false; }
  // Whether a learned model gives the commands (a network, or a blend of one with its physics).
  virtual bool learned() const { return false; }
  // For each vehicle's current state (as the caller feeds it): the share of the command the learned
  // part has authority over, in [0, 1]: 1 for a network, 0 for a physical law, the support gate for a
  // blend (1 inside the training support, 0 where its physics drives alone). What a study's
  // accounting counts as "learned" (>= 0.5) or "own physics" (< 0.5).
  virtual void learned_shares(std::span<const CfState> current, std::span<double> out) const {
    (void)current;
    const double share = learned() ? 1.0 : 0.0;  // (one virtual call, not one per vehicle)
    for (double& x : out) x = share;
  }

  // How many threads one batched call may use (models that split their vehicles across threads do;
  // 1, the default, keeps every call on the calling thread).
  virtual void set_threads(int /*threads*/) {}

  // Model parameters (or weights) as stored in the model file's "params" object.
  virtual nlohmann::json params_json() const = 0;

  virtual std::unique_ptr<CarFollowingModel> clone() const = 0;
};

}  // namespace racer
