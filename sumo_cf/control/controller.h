#pragma once
// Drives chosen SUMO vehicles with a CarFollowingModel, one step at a time:
//   read every vehicle (speed, leader, gap) -> push its history -> ONE batched inference call for
//   all controlled vehicles, each window fed through the envelope policy (eval/envelope.h) ->
//   v' = max(0, v + a dt) through racer::integrate_step (kSumoEuler, the offline evaluator's SUMO
//   mode) -> Vehicle.setSpeed(v').
// SUMO applies a setSpeed during the NEXT simulation step (measured on 1.15), which is exactly the
// Euler update "choose a at state k, move to k+1"; so offline rollouts and SUMO agree step for step.
//
// API (stable; other studies build on it):
//   Controller(model, options)     options.envelope: the model file's; options.safety: the driver layer
//   add(api, id, mode)             start driving (or scripting) a vehicle that is in the network
//   remove(id)                     it left the network (no SUMO call)
//   set_mode / set_scripted_speed  warm-ups and scripted disturbances
//   step(api)                      once per simulation step, before Simulation.step()
//   compute(vehicles, commanded)   the pure part of step(): feed, one model call, integrate
//   metrics_json()                 counts for a study's metrics.json (see there)
//
// Leader and gap: getLeader(id, look-ahead) returns the gap minus the follower's minGap; we add the
// vType's minGap back to get the bumper-to-bumper spacing the models were trained on.
// Speed limit: the commanded speed is capped at the lane's limit (cap_at_speed_limit), and a lower
// limit ahead is seen as a virtual leader (SpeedZone).
// Free road (no leader within the look-ahead, which is at least the envelope's s_max): a car-following
// model has nothing to follow, and an ACC then runs its set-speed controller. So does racer:
//   a = clamp(free_road_gain (v_set - v), -decel, accel),  v_set = Vehicle.getAllowedSpeed
// and while following, as an ACC does, the smaller of that and the model's command, the model's
// fading into it over the look-ahead's last free_road_band_m (eval/set_speed.h: continuous and
// rational across the look-ahead; a step where the set-speed rule has the command counts as free
// road)
// (the lane's limit times the car's speedFactor, capped by the vType's maxSpeed; with
// set_speed_from_road also the ACC law's set speed while following), bounded by the
// vType's accel and decel; the model is not called. Its history keeps being pushed with a virtual
// leader at s_max driving at v_set, and when a leader appears the leader-change rule below rebases it.
// Leader changes (a cut-in, a cut-out, the car's own lane change, a merge; in SUMO each is one step):
// the window the model reads was recorded behind another vehicle. The rule: when the leader's id
// differs from the last step's, the older rows are rewritten as if the new leader had been there
// all along at its current speed: the follower's own past speeds stay (they are true), the leader's
// past speed becomes its current one, the past spacings are integrated backwards from the current
// one (HistoryBuffer::rebase_to_latest_leader). A memoryless model is unaffected; a window model
// sees a consistent, steady leader instead of a jump in spacing inside its window.
// Recurrent models (the streaming racer-s) carry a state per vehicle: it is started from the
// vehicle's history window (the warm-up, CarFollowingModel::start_states) at its first step driven
// by the model, the same rows the offline evaluator's warm-up gives it, and from then on each step
// reads only the current state and advances the state past it; so a vehicle's trajectory is the
// evaluator's step for step (tests/sumo/test_parity.cpp). The advance is not needed until the next
// step, so it runs on a background thread while SUMO moves the vehicles (overlap_state_advance),
// in chunks of vehicles the calling thread joins in on when it needs the states before the
// background thread is done (so neither core idles while the other finishes the advance).
// The state is carried only while the model drives the vehicle step after step: a step where it
// does not (scripted, free road, handed over) or a leader change (whose rule rebases the history)
// starts it afresh from the history window at the next model step, so a recurrent model reads
// exactly what a window model would.
// Envelope: every window row is fed through EnvelopePolicy::feed (s, v, r each clamped, vl = v + r),
// which keeps a rational model rational in the state the car is really in. A model that is
// CarFollowingModel::defined_everywhere() (a physical law, or a learned model blended with its
// car's physics) is instead fed the true state: it has its own answer everywhere, and a clamp would
// only make it answer for another state. (Read once at construction, not per vehicle.)
// Driver layer (options.safety, control/safety.h): with SafetyMode::kSumo SUMO's safe speed bounds
// every command (counted as an intervention whenever it changed it), and a vehicle whose current
// state leaves the envelope's hand-over bounds is driven by SUMO's model of its own vType until the
// policy's hysteresis takes it back (HandoverLatch). Its history keeps being recorded meanwhile, so
// the model resumes on the states the vehicle really lived. The free-road rule's command is bounded
// the same way. A model that is defined everywhere is never handed over for leaving the envelope
// (its physics drives there); SUMO's safe speed still bounds it.
// Accounting (DriverCounts): every vehicle-step the model is responsible for (not scripted) is
// exactly one of learned (the model's command, its learned part in authority:
// CarFollowingModel::learned_shares >= 0.5, one batched call per step over the fed current
// states), own physics (the model's command, share < 0.5), free road (the set-speed rule's command:
// no leader, or the smaller one while following), bounded by SUMO's safe speed (racer's command, changed by SUMO), handed to SUMO
// (handed over or released). SUMO's change is seen one step late (the next reading against the
// command), so a step's class is counted when its outcome is known; commands still pending count
// as issued (at remove(), and in metrics_json for the vehicles still driven).
// Why SUMO's safe speed bounded a command (InterventionCause, DriverCounts::by_cause): each bounded
// step gets exactly one cause, decided when the bound is seen (the next reading) from what the
// step already read plus, on bounded steps only, one getFollowSpeed (and the leader's decel), the
// leader's lane when racer does not drive the leader, and getNextTLS where the leader does not
// explain the bound. Per step the controller reads one more value, the vehicle's lane (subscribed
// over libtraci). First the bound is tested against the leader: SUMO's speed is at least what the
// guard's car-following model allows behind the leader the command was computed for (the issued
// state v, s, vl) less 0.01 m/s: the leader explains it. Then, in this order:
//   insertion          the car has been driven for less than kCauseWindowS (SUMO inserted it at a
//                      speed and gap of its choosing), whatever explains the bound;
//   leader explains it:
//     own_lane_change  the car changed lanes on an edge within kCauseWindowS;
//     cut_in           its leader changed to a closer car (spacing 1 m less than before, behind a
//                      leader or within 50 m) within kCauseWindowS, the car not having changed lanes;
//     merge_or_junction the car or its leader is on a junction's internal lane (':...');
//     car_following    none of these: the model's command was faster than the guard's safe speed
//                      behind a leader it had been following (a genuinely tight command);
//   the leader does not explain it (or there is none):
//     merge_or_junction the car or its current leader is on a junction's internal lane;
//     signal           a red or yellow traffic light ahead, closer than the leader: a signal stop,
//                      counted apart from the interventions (also with --safety off, where the
//                      speed mode keeps the traffic rules: safety.h);
//     own_lane_change  a lane change within kCauseWindowS (LC2013's speed requests);
//     road_ahead       something else SUMO sees ahead: the lane's end (an acceleration lane), a
//                      lower speed limit on the next edge (racer caps the command at the current
//                      lane's limit only), a junction's right of way before the car reaches it.
// Non-finite model output: the vehicle is released to SUMO's own model (setSpeed -1, speed mode 31)
// for the rest of the run and a warning is logged; the run continues. It stays released: a model
// that produced NaN/inf once is outside its domain.
#include <array>
#include <atomic>
#include <chrono>
#include <functional>
#include <map>
#include <memory>
#include <span>
#include <string>
#include <unordered_map>
#include <vector>

#include "common/worker_pool.h"
#include "control/safety.h"
#include "control/vehicle_state.h"
#include "eval/envelope.h"
#include "eval/set_speed.h"
#include "models/car_following_model.h"
#include "sim/backend.h"

namespace racer::sumo {

// A lower speed limit ahead (the bottleneck's slow section). Models know nothing of speed limits,
// so a vehicle on `approach_edge` that is faster than `limit` also sees a virtual leader standing at
// the end of that edge and driving at `limit`, within the look-ahead; the model is asked for both
// (one batched call) and the lower acceleration is applied, as a driver who sees the sign brakes for
// whichever asks more. (For LSTM models the virtual leader replaces only the current state of the
// window; the earlier states keep the real leader.)
struct SpeedZone {
  std::string approach_edge;
  double approach_edge_length = 0.0;
  double limit = 0.0;
};

struct ControllerOptions {
  double dt = 0.1;
  Envelope envelope;
  SafetyOptions safety;        // off: racer's command is applied exactly, nothing takes over
  std::string guard_type;      // with safety on: the guard vType's id (write_guard_vtype)
  // With safety on, per vType the vehicles depart with: its own guard (racer-sumo run drives several
  // types of a user's scenario with one model, each guarded with its own length, vClass, emission
  // class; append_guard_vtype). A type not listed uses guard_type.
  std::map<std::string, std::string> guard_types;
  double lookahead_m = 200.0;  // raised to at least envelope.s_max; on a ring pass >= its length
  std::vector<SpeedZone> zones;
  // An ACC is gap control under a set speed: the commanded speed never exceeds the lane's limit
  // (Vehicle.getAllowedSpeed). Without it a model fed a clamped "far" spacing can keep
  // accelerating (a linear law at s = 150 m wants 120 m/s).
  bool cap_at_speed_limit = true;
  bool free_road_rule = true;   // off: the model reads the virtual leader at s_max instead
  // The ACC's set speed (CfState::set_speed): the road's desired speed for the car (the lane's
  // limit with its speedFactor, Vehicle.getAllowedSpeed) when on, as a driver sets an ACC on a
  // road; off: the model's calibrated v_set (a test-track replay, where that is the setting the
  // data was driven with). Only models with a set speed read it (the ACC law, blends, racer-phys).
  bool set_speed_from_road = true;
  double free_road_gain = SetSpeedControl{}.gain;  // 1/s (eval/set_speed.h)
  // While following (free_road_rule on), the command is at most the set-speed rule's, and over the
  // look-ahead's last free_road_band_m metres the model's command fades into it, so the command is
  // continuous and rational where a leader enters or leaves the look-ahead (eval/set_speed.h).
  double free_road_band_m = SetSpeedControl{}.band_m;
  std::function<void(const std::string&)> warn;  // default: "racer-sumo: warning: ..." on stderr
  // Threads one batched model call may use (CarFollowingModel::set_threads; the network splits
  // large batches of vehicles over them).
  int threads = 1;
  // Recurrent models: advance the states on a background thread while SUMO steps (the results
  // are the same either way; off runs the advance inside step()).
  bool overlap_state_advance = true;
  // The network has traffic lights: every car's next one is read every step (the signal cap, the
  // red-light count, the cause of a bound). Off where there are none (racer's own roads), saving a
  // getNextTLS per car and step.
  bool read_signals = true;
};

// Why SUMO's safe speed changed a command (see above); the names are metrics.json's.
// kSignal comes last and is not an intervention: a step SUMO bounded for a traffic light is a
// signal stop (DriverCounts::signal_stops), which a car stopping at a red light does whoever drives.
// kScheduledStop neither: SUMO holds a car standing at a stop of its route (a taxi waiting for its
// next request, a bus at its stop) whatever racer commands.
enum class InterventionCause : unsigned char {
  kInsertion, kCutIn, kOwnLaneChange, kMergeOrJunction, kRoadAhead, kCarFollowing, kSignal, kScheduledStop
};
inline constexpr std::size_t kInterventionCauses = 6;  // the causes before kSignal
const char* to_string(InterventionCause cause);  // "insertion", "cut_in", ...
inline constexpr double kCauseWindowS = 3.0;    // how recent an insertion, lane change or cut-in counts

// The free-road rule's speed after one step dt from speed v towards v_set (see above;
// set_speed_accel of eval/set_speed.h, integrated).
double free_road_speed(double v, double v_set, double accel_max, double decel_max, double gain, double dt);

class Controller {
 public:
  Controller(const CarFollowingModel& model, ControllerOptions options);
  ~Controller();
  Controller(const Controller&) = delete;
  Controller& operator=(const Controller&) = delete;

  // Starts controlling (or scripting) a vehicle that is in the network now.
  void add(SumoBackend& api, const std::string& id, Mode mode = Mode::kControlled);
  void remove(const std::string& id);  // e.g. it arrived; no SUMO call
  bool has(const std::string& id) const { return index_of_id_.count(id) != 0; }

  // A scripted vehicle's speed for the coming step; switch a vehicle between scripted and controlled.
  // SUMO teleported the vehicle (a jam): what it passed meanwhile it did not drive past (no
  // red-light violation for a car SUMO moved past the light). Call before step().
  void teleported(const std::string& id);
  void set_scripted_speed(const std::string& id, double speed);
  void set_mode(const std::string& id, Mode mode);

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
    ClampCounts& operator+=(const ClampCounts& o) {
      s += o.s;
      v += o.v;
      r += o.r;
      any += o.any;
      return *this;
    }
  };
  std::size_t model_calls() const { return model_calls_; }
  std::size_t free_road_steps() const { return free_road_steps_; }
  std::size_t leader_changes() const { return leader_changes_; }
  const ClampCounts& clamped() const { return clamped_; }
  // The driver layer's counts over the vehicle-steps the model was responsible for (every step of a
  // vehicle not scripted: controlled, handed over or released).
  // vehicle_steps = learned + own_physics + free_road + interventions + handover_steps, once every
  // issued command's outcome is known (metrics_json counts the pending ones as issued).
  struct DriverCounts {
    std::size_t vehicle_steps = 0;   // responsible vehicle-steps
    std::size_t model_steps = 0;     // of those, racer's command (the model's or the free-road rule's) was issued
    std::size_t interventions = 0;   // of those, SUMO's safe speed applied something else (safe_speed_bounded)
    std::size_t handover_steps = 0;  // of those, SUMO's model drove (handed over or released: handed_to_sumo)
    std::size_t handovers = 0;       // hand-over events
    // Issued commands SUMO applied as given (outcome known), by who gave them.
    std::size_t learned = 0, own_physics = 0, free_road = 0;
    // Of the interventions, those on a free-road rule's command (left out of own_command_share too).
    std::size_t bounded_free_road = 0;
    // The interventions by cause (InterventionCause's order); they sum to interventions.
    std::array<std::size_t, kInterventionCauses> by_cause{};
    // Issued commands SUMO changed for a traffic light (signal_stop; not interventions), and the
    // stop lines racer's cars crossed on red (a reading of red at the last step, passed since).
    std::size_t signal_stops = 0;
    std::size_t red_light_violations = 0;
    // Issued commands SUMO held because the car stands at a stop of its route (scheduled_stop).
    std::size_t scheduled_stops = 0;
    // A fleet's counts are the sums of its controllers' (metrics_json).
    DriverCounts& operator+=(const DriverCounts& o) {
      vehicle_steps += o.vehicle_steps;
      model_steps += o.model_steps;
      interventions += o.interventions;
      handover_steps += o.handover_steps;
      handovers += o.handovers;
      learned += o.learned;
      own_physics += o.own_physics;
      free_road += o.free_road;
      bounded_free_road += o.bounded_free_road;
      for (std::size_t k = 0; k < kInterventionCauses; ++k) by_cause[k] += o.by_cause[k];
      signal_stops += o.signal_stops;
      scheduled_stops += o.scheduled_stops;
      red_light_violations += o.red_light_violations;
      return *this;
    }
  };
  // The counts so far, the pending commands not yet included.
  const DriverCounts& driver_counts() const { return driver_counts_; }
  // Wall-clock seconds step() spent, summed over the run: reading the vehicles from SUMO (speeds,
  // leaders, limits), the model (the batched call and, for a recurrent model, waiting for the last
  // step's advance), and commanding the speeds. What bench_sumo reports per vehicle and step.
  // For a recurrent model with the overlapped advance also: advance, the background thread's busy
  // time, and wait, the part of `model` the step spent finishing the last advance (its own chunks
  // and then waiting; not counted: finishing it because a vehicle came or went) - where a
  // streaming model's cost hides behind SUMO and where not.
  struct StepSeconds {
    double read = 0, model = 0, command = 0;
    double advance = 0, wait = 0;
    StepSeconds& operator+=(const StepSeconds& o) {
      read += o.read;
      model += o.model;
      command += o.command;
      advance += o.advance;
      wait += o.wait;
      return *this;
    }
  };
  const StepSeconds& step_seconds() const { return step_seconds_; }
  // For a study's metrics.json: fallbacks, inference_calls, model_calls, the clamp counts and
  // fraction, safety (off | sumo), safety_interventions (per 1000 responsible vehicle-steps),
  // interventions, handover_share, handovers, responsible_vehicle_steps, controller_seconds
  // (step_seconds), and
  //   drivers: {learned, own_physics, free_road, safe_speed_bounded, handed_to_sumo} (the counts,
  //     summing to responsible_vehicle_steps) and each one's *_share of the responsible steps
  //     (null without any); interventions_by_cause: {insertion, cut_in, own_lane_change,
  //     merge_or_junction, signal, road_ahead, car_following} (counts summing to safe_speed_bounded)
  //     and each one's *_share of the bounded steps (null without any); safe_speed_bounded_free_road:
  //     of the bounded steps, those on a free-road rule's command;
  //   own_command_share: (learned + own_physics) / (responsible - free_road - bounded free-road
  //     steps), the share of the steps
  //     where there was something to follow that the car's own model drove as it commanded; free
  //     road is left out because there the set-speed rule drives, whatever the model (null when
  //     every responsible step was free road, or there was none).
  nlohmann::json metrics_json() const;
  // The same over several controllers (a heterogeneous platoon: one per follower model), summed.
  static nlohmann::json metrics_json(std::span<const Controller* const> controllers);
  const ControllerOptions& options() const { return options_; }
  const EnvelopePolicy& policy() const { return policy_; }
  // Waits for the recurrent states' advance launched by the last step (every member that reads
  // or changes vehicles does this first; callers reading vehicles()' states call it too).
  void finish_state_advance();

 private:
  // step() in its three parts, per vehicle then for the batch (controller.cpp says what each does).
  void read(SumoBackend& api, ControlledVehicle& veh, double now);
  void decide(SumoBackend& api, ControlledVehicle& veh);
  void command(SumoBackend& api);
  // Recurrent models: starts the batch's new states, the accelerations into accel_ (the n vehicles,
  // then their speed zones' virtual leaders read from the same states), then the advance of the n.
  void compute_recurrent(std::span<ControlledVehicle* const> vehicles);
  const std::string& guard_of(const ControlledVehicle& veh) const;
  // What the model reads for a state or a window: the envelope policy's clamp, or the true state
  // for a model that is defined everywhere.
  CfState fed(const CfState& x) const { return defined_everywhere_ ? x : policy_.feed(x); }
  // The vehicle's set-speed rule (eval/set_speed.h): its lane's limit, its vType's bounds.
  SetSpeedControl set_speed_control(const ControlledVehicle& veh) const {
    return {veh.road_set_speed, options_.free_road_gain, veh.accel_max, veh.decel_max, options_.lookahead_m,
            options_.free_road_band_m};
  }
  void feed(std::span<CfState> window) const {
    if (!defined_everywhere_) policy_.feed(window);
  }
  // An issued command whose outcome is known: bounded (SUMO changed it) or as its driver gave it.
  void count_outcome(const ControlledVehicle& veh, bool bounded, InterventionCause cause = InterventionCause::kCarFollowing);
  // This step's reading of the car's next traffic light (veh.signal), counting a red light it
  // crossed since the last one (red_light_violations).
  void read_signal(SumoBackend& api, ControlledVehicle& veh, double v_now, double now);
  // The speed a command may have at the next traffic light when it says stop (red: always; yellow:
  // where the car can stop at its decel), from this step's reading; infinity otherwise.
  double signal_speed_cap(const ControlledVehicle& veh) const;
  // The cause of the intervention seen at this reading (see above): called before the vehicle's
  // state is updated (veh.state, last_speed and leader are still the issued step's), its lane,
  // leader slot and timers already updated; `leader_now` is this step's leader ("" none).
  InterventionCause cause_of(SumoBackend& api, const ControlledVehicle& veh, double v_now, double now,
                             const std::string& leader_now, const std::string& lane_before) const;
  // Hands the car over (a hand-over event the first time): with the gap too short for the model it
  // keeps its guard (racer asks for the free-road rule's speed, SUMO's safe speed bounds it),
  // otherwise SUMO's model of its own vType drives it. Switches between the two as the gap changes.
  void hand_over(SumoBackend& api, ControlledVehicle& veh, bool gap_too_short);
  void take_back(SumoBackend& api, ControlledVehicle& veh);

  std::unique_ptr<CarFollowingModel> model_;
  // Recurrent models with overlap_state_advance: the copy that advances the states beside the
  // simulation, on its one background thread (a second thread there would only compete with SUMO's),
  // and the one-thread copy with which the calling thread takes the chunks still left when it needs
  // the states (finish_state_advance).
  std::unique_ptr<CarFollowingModel> advance_model_, finish_model_;
  // Advances the chunks of the last launched advance that nobody has claimed yet, with `model`.
  void advance_chunks(const CarFollowingModel& model);
  ControllerOptions options_;
  EnvelopePolicy policy_;
  std::size_t history_length_;
  int hold_steps_ = 1;
  bool defined_everywhere_ = false;  // model_->defined_everywhere(), read once
  std::vector<ControlledVehicle> vehicles_;
  std::unordered_map<std::string, std::size_t> index_of_id_;
  std::size_t fallbacks_ = 0;
  std::size_t inference_calls_ = 0;
  std::size_t model_calls_ = 0;
  std::size_t free_road_steps_ = 0, leader_changes_ = 0;
  ClampCounts clamped_;
  DriverCounts driver_counts_;
  StepSeconds step_seconds_;
  // Scratch reused every step (no allocation in steady state).
  std::vector<ControlledVehicle*> batch_, free_road_batch_;
  std::vector<CfState> windows_;
  std::vector<std::size_t> zone_of_;
  std::vector<double> accel_, commanded_;
  // The learned part's share per model call (learned_shares), and for window models the fed current
  // states it reads (each window's last row; a recurrent model's are current_).
  std::vector<double> shares_;
  std::vector<double> followed_s_;  // per vehicle of a compute(): the spacing its applied command was for
  std::vector<CfState> fed_now_;
  // Recurrent models: the batch's (fed) current states and state pointers, the windows of the
  // states to start, and the thread that advances the states between steps.
  std::vector<CfState> current_;
  std::vector<double*> states_, start_states_;
  std::vector<const double*> read_states_;
  // It polls for the next advance for 3 ms after each one instead of sleeping (AsyncWorker): that is
  // longer than a libsumo step at N = 1000, and waking a sleeping thread costs a visible share of a
  // step. Polling yields the core, so two such runs at once on 2 cores (as a sweep's --jobs 2 runs
  // them) still gain. bench_sumo prints racer-s's steps per second next to SUMO alone and the
  // advance's wait per step (docs/results.md, "Learned ACC at traffic scale").
  AsyncWorker advance_{std::chrono::milliseconds(3)};
  // The launched advance: its rows (the first advance_total_ of current_), and the next chunk to
  // claim; written before the launch and read by both threads until finish_state_advance returns.
  std::size_t advance_total_ = 0;
  std::atomic<std::size_t> advance_next_{0};
  double advance_busy_s_ = 0;  // written by the background job only, read after the wait
};

}  // namespace racer::sumo
