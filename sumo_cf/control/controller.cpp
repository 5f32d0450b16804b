#include "control/controller.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <iostream>
#include <limits>
#include <sstream>
#include <string_view>

#include "common/error.h"
#include "common/timing.h"
#include "eval/integrator.h"

namespace racer::sumo {
namespace {

// A command SUMO applied differs from racer's by more than rounding: an intervention.
constexpr double kInterventionTolerance = 1e-6;  // m/s

// Vehicles per chunk of an overlapped advance: two of the network's blocks, so a chunk keeps the
// kernels' efficiency, and about ten chunks at N = 1000 for the calling thread to share.
constexpr std::size_t kAdvanceChunk = 128;

bool internal_lane(const std::string& lane) { return !lane.empty() && lane.front() == ':'; }

// The edge a lane belongs to: its id without the "_index" suffix.
std::string_view edge_of(std::string_view lane) { return lane.substr(0, lane.rfind('_')); }

// Red for the car: red, or red-yellow (still red until green).
bool red_signal(char state) { return state == 'r' || state == 'R' || state == 'u'; }

// A traffic light's state for a vehicle that stops it: red, yellow, red-yellow, or a stop sign's.
bool stopping_signal(char state) { return state == 'r' || state == 'y' || state == 'u' || state == 's' || state == 'R' || state == 'Y'; }

// SUMO's speed is below the guard's speed behind the leader by more than this: the leader does
// not explain the bound (getFollowSpeed and the step's safe speed agree to rounding).
constexpr double kLeaderExplainsTolerance = 0.01;  // m/s

// A red light read at most this much beyond a step's travel and passed since counts as run
// (rounding: SUMO's positions and distances are doubles of the same update).
constexpr double kStopLineTolerance = 1e-3;  // m
constexpr double kImplausibleGap = 1e6;  // m
constexpr std::size_t kViolationsReported = 5;  // per controller: warned with their details

}  // namespace

const char* to_string(InterventionCause cause) {
  switch (cause) {
    case InterventionCause::kInsertion: return "insertion";
    case InterventionCause::kCutIn: return "cut_in";
    case InterventionCause::kOwnLaneChange: return "own_lane_change";
    case InterventionCause::kMergeOrJunction: return "merge_or_junction";
    case InterventionCause::kSignal: return "signal";
    case InterventionCause::kScheduledStop: return "scheduled_stop";
    case InterventionCause::kRoadAhead: return "road_ahead";
    case InterventionCause::kCarFollowing: return "car_following";
  }
  return "car_following";
}

double free_road_speed(double v, double v_set, double accel_max, double decel_max, double gain, double dt) {
  const double a = set_speed_accel({v_set, gain, accel_max, decel_max}, v);
  double s = 0.0, v_next = v;
  integrate_step(Integrator::kSumoEuler, dt, a, v_set, v_set, s, v_next);
  return v_next;
}

Controller::Controller(const CarFollowingModel& model, ControllerOptions options)
    : model_(model.clone()), options_(std::move(options)) {
  if (!(options_.dt > 0.0)) throw InputError("the controller step must be > 0 s");
  if (options_.threads < 1) throw InputError("the controller needs at least one thread for the model");
  model_->set_threads(options_.threads);
  if (model_->recurrent() && options_.overlap_state_advance) {
    advance_model_ = model_->clone();
    advance_model_->set_threads(1);
    finish_model_ = model_->clone();
    finish_model_->set_threads(1);
  }
  history_length_ = static_cast<std::size_t>(std::max(1, model_->history_length()));
  defined_everywhere_ = model_->defined_everywhere();
  policy_ = EnvelopePolicy(options_.envelope, options_.safety.handover);
  hold_steps_ = policy_.hold_steps(static_cast<int>(history_length_));
  options_.lookahead_m = std::max(options_.lookahead_m, options_.envelope.s_max);
  if (!(options_.free_road_band_m > 0.0)) throw InputError("the free-road band must be > 0 m");
  options_.free_road_band_m = std::min(options_.free_road_band_m, options_.lookahead_m);
  if (options_.safety.on() && options_.guard_type.empty() && options_.guard_types.empty()) {
    throw std::invalid_argument("Controller: the safety layer needs the guard vType (ControllerOptions::guard_type)");
  }
  if (!options_.warn) {
    options_.warn = [](const std::string& message) { std::cerr << "racer-sumo: warning: " << message << "\n"; };
  }
}

Controller::~Controller() {
  try {
    finish_state_advance();
  } catch (...) {
    // A failed advance is reported by the step that waits for it; at destruction nobody does.
  }
}

void Controller::advance_chunks(const CarFollowingModel& model) {
  const std::size_t chunks = (advance_total_ + kAdvanceChunk - 1) / kAdvanceChunk;
  for (std::size_t k; (k = advance_next_.fetch_add(1, std::memory_order_relaxed)) < chunks;) {
    const std::size_t first = k * kAdvanceChunk, n = std::min(kAdvanceChunk, advance_total_ - first);
    model.advance_states(std::span<const CfState>(current_.data() + first, n), std::span<double* const>(states_.data() + first, n));
  }
}

void Controller::finish_state_advance() {
  if (!advance_.pending()) return;
  std::exception_ptr error;
  try {
    advance_chunks(*finish_model_);
  } catch (...) {
    error = std::current_exception();
  }
  advance_.wait();  // (always: the background job reads the same vectors)
  step_seconds_.advance = advance_busy_s_;
  if (error) std::rethrow_exception(error);
}

void Controller::add(SumoBackend& api, const std::string& id, Mode mode) {
  if (has(id)) return;
  finish_state_advance();  // vehicles_ may grow, and the advance in flight writes its states
  ControlledVehicle v;
  v.id = id;
  v.min_gap = api.min_gap(id);
  v.own_type = api.type_id(id);
  v.history = HistoryBuffer(history_length_);
  v.recurrent.assign(model_->recurrent_size(), 0.0);
  v.mode = mode;
  v.scripted_speed = api.speed(id);
  v.accel_max = api.accel(id);  // of its own vType (the free-road rule's bounds), before any guard type
  v.decel_max = api.decel(id);
  if (options_.safety.on()) {
    api.set_type(id, guard_of(v));
    api.set_speed_mode(id, kGuardSpeedMode);
  } else {
    api.set_speed_mode(id, kSpeedModeRules);
  }
  index_of_id_[id] = vehicles_.size();
  vehicles_.push_back(std::move(v));
}

const std::string& Controller::guard_of(const ControlledVehicle& veh) const {
  const auto it = options_.guard_types.find(veh.own_type);
  return it == options_.guard_types.end() ? options_.guard_type : it->second;
}

void Controller::remove(const std::string& id) {
  auto it = index_of_id_.find(id);
  if (it == index_of_id_.end()) return;
  finish_state_advance();  // the advance in flight may be writing this vehicle's state
  const std::size_t i = it->second;
  // Its last command's outcome will never be read: it counts as issued.
  if (vehicles_[i].check_command) count_outcome(vehicles_[i], false);
  index_of_id_.erase(it);
  if (i + 1 != vehicles_.size()) {
    vehicles_[i] = std::move(vehicles_.back());
    index_of_id_[vehicles_[i].id] = i;
  }
  vehicles_.pop_back();
}

nlohmann::json Controller::metrics_json() const {
  const Controller* self = this;
  return metrics_json(std::span<const Controller* const>(&self, 1));
}

nlohmann::json Controller::metrics_json(std::span<const Controller* const> controllers) {
  std::size_t fallbacks = 0, inference_calls = 0, model_calls = 0, free_road_steps = 0, leader_changes = 0;
  ClampCounts clamped;
  DriverCounts d;
  StepSeconds t;
  bool road_set_speed = false;  // (one study sets it alike for all its controllers)
  for (const Controller* c : controllers) {
    road_set_speed = road_set_speed || c->options_.set_speed_from_road;
    t += c->step_seconds_;
    fallbacks += c->fallbacks_;
    inference_calls += c->inference_calls_;
    model_calls += c->model_calls_;
    free_road_steps += c->free_road_steps_;
    leader_changes += c->leader_changes_;
    clamped += c->clamped_;
    d += c->driver_counts_;
    // Commands whose outcome the next step would tell: as issued (so the classes sum now).
    for (const ControlledVehicle& veh : c->vehicles_) {
      if (!veh.check_command) continue;
      switch (veh.driver) {
        case Driver::kLearned: ++d.learned; break;
        case Driver::kOwnPhysics: ++d.own_physics; break;
        case Driver::kFreeRoad: ++d.free_road; break;
        case Driver::kSignal: ++d.signal_stops; break;
      }
    }
  }
  const double calls = static_cast<double>(model_calls);
  const double steps = static_cast<double>(d.vehicle_steps);
  const auto per = [&](std::size_t n, double scale) { return steps > 0 ? scale * static_cast<double>(n) / steps : 0.0; };
  const SafetyMode mode = controllers.empty() ? SafetyMode::kOff : controllers.front()->options_.safety.mode;
  const auto share = [&](std::size_t k) { return steps > 0 ? nlohmann::json(static_cast<double>(k) / steps) : nlohmann::json(nullptr); };
  nlohmann::json drivers{{"learned", d.learned},
                               {"own_physics", d.own_physics},
                               {"free_road", d.free_road},
                               {"safe_speed_bounded", d.interventions},
                               {"signal_stop", d.signal_stops},
                               {"scheduled_stop", d.scheduled_stops},
                               {"handed_to_sumo", d.handover_steps},
                               {"learned_share", share(d.learned)},
                               {"own_physics_share", share(d.own_physics)},
                               {"free_road_share", share(d.free_road)},
                               {"safe_speed_bounded_share", share(d.interventions)},
                               {"signal_stop_share", share(d.signal_stops)},
                               {"scheduled_stop_share", share(d.scheduled_stops)},
                               {"handed_to_sumo_share", share(d.handover_steps)}};
  nlohmann::json causes = nlohmann::json::object();
  for (std::size_t k = 0; k < kInterventionCauses; ++k) causes[to_string(static_cast<InterventionCause>(k))] = d.by_cause[k];
  for (std::size_t k = 0; k < kInterventionCauses; ++k) {
    causes[std::string(to_string(static_cast<InterventionCause>(k))) + "_share"] =
        d.interventions > 0 ? nlohmann::json(static_cast<double>(d.by_cause[k]) / static_cast<double>(d.interventions))
                            : nlohmann::json(nullptr);
  }
  drivers["interventions_by_cause"] = std::move(causes);
  // Of safe_speed_bounded, the free-road rule's commands (own_command_share leaves them out).
  drivers["safe_speed_bounded_free_road"] = d.bounded_free_road;
  // Free road is left out of the own-command share: there the set-speed rule drives, whatever the model.
  // (A free-road command SUMO bounded, at a red light or a lane's end, is free road all the same.)
  const std::size_t following = d.vehicle_steps - d.free_road - d.bounded_free_road;
  const nlohmann::json own = following > 0 ? nlohmann::json(static_cast<double>(d.learned + d.own_physics) / static_cast<double>(following))
                                           : nlohmann::json(nullptr);
  return {{"fallbacks", fallbacks},
          {"inference_calls", inference_calls},
          {"model_calls", model_calls},
          {"free_road_steps", free_road_steps},
          {"leader_changes", leader_changes},
          {"envelope_clamped", {{"s", clamped.s}, {"v", clamped.v}, {"r", clamped.r}, {"any", clamped.any}}},
          {"envelope_clamped_fraction", calls > 0 ? static_cast<double>(clamped.any) / calls : 0.0},
          {"safety", to_string(mode)},
          {"set_speed", road_set_speed ? "road" : "model"},
          {"responsible_vehicle_steps", d.vehicle_steps},
          {"interventions", d.interventions},
          {"signal_stops", d.signal_stops},
          {"red_light_violations", d.red_light_violations},
          {"scheduled_stops", d.scheduled_stops},
          {"safety_interventions", per(d.interventions, 1000.0)},
          {"handovers", d.handovers},
          {"handover_share", per(d.handover_steps, 1.0)},
          {"own_command_share", own},
          {"drivers", drivers},
          {"controller_seconds",
           {{"read", t.read}, {"model", t.model}, {"command", t.command}, {"advance", t.advance}, {"wait", t.wait}}}};
}

const ControlledVehicle& Controller::vehicle(const std::string& id) const {
  auto it = index_of_id_.find(id);
  if (it == index_of_id_.end()) throw std::out_of_range("not a controlled vehicle: " + id);
  return vehicles_[it->second];
}

void Controller::set_scripted_speed(const std::string& id, double speed) {
  auto it = index_of_id_.find(id);
  if (it == index_of_id_.end()) throw std::out_of_range("not a controlled vehicle: " + id);
  vehicles_[it->second].scripted_speed = speed;
}

void Controller::set_mode(const std::string& id, Mode mode) {
  auto it = index_of_id_.find(id);
  if (it == index_of_id_.end()) throw std::out_of_range("not a controlled vehicle: " + id);
  auto& v = vehicles_[it->second];
  if (v.mode == Mode::kReleased || mode == Mode::kHandedOver || mode == Mode::kReleased) return;  // ours to decide
  // A handed-over vehicle the caller scripts or hands back is taken back in the next step();
  // the latch starts afresh.
  if (v.mode == Mode::kHandedOver) {
    v.take_back_pending = true;
    v.latch.reset();
  }
  if (v.mode != mode) v.recurrent_started = false;  // a state is carried only while the model drives
  v.mode = mode;
}

void Controller::count_outcome(const ControlledVehicle& veh, bool bounded, InterventionCause cause) {
  if (bounded && cause == InterventionCause::kSignal) {
    ++driver_counts_.signal_stops;
    return;
  }
  if (bounded && cause == InterventionCause::kScheduledStop) {
    ++driver_counts_.scheduled_stops;
    return;
  }
  if (bounded) {
    ++driver_counts_.interventions;
    ++driver_counts_.by_cause[static_cast<std::size_t>(cause)];
    if (veh.driver == Driver::kFreeRoad) ++driver_counts_.bounded_free_road;
    return;
  }
  switch (veh.driver) {
    case Driver::kLearned: ++driver_counts_.learned; break;
    case Driver::kOwnPhysics: ++driver_counts_.own_physics; break;
    case Driver::kFreeRoad: ++driver_counts_.free_road; break;
    case Driver::kSignal: ++driver_counts_.signal_stops; break;
  }
}

void Controller::read_signal(SumoBackend& api, ControlledVehicle& veh, double v_now, double now) {
  SignalReading signal = api.next_signal(veh.id);
  // A red light passed: the last reading had it red ahead within what the car covered in the
  // step (at most its faster speed of the two readings times dt, whether SUMO integrates by Euler
  // or ballistically), and now another light (or none) is next. A car standing at the line that
  // SUMO teleports away (a jam; the teleport may end steps later) covered nothing and ran no
  // light (highway.sumocfg had such a one). Yellow is not counted: SUMO's own cars pass on
  // yellow where they cannot stop.
  const SignalReading& was = veh.signal;
  const bool passed = signal.tls != was.tls || signal.link != was.link || signal.distance > was.distance + 1.0;
  const double covered = std::max(v_now, veh.last_speed) * options_.dt;
  if ((was.state == 'r' || was.state == 'R') && passed && covered > 0.0 && was.distance <= covered + kStopLineTolerance) {
    if (++driver_counts_.red_light_violations <= kViolationsReported) {
      std::ostringstream msg;
      msg << "t=" << now << " s: vehicle '" << veh.id << "' crossed the stop line of traffic light '" << was.tls << "' (link "
          << was.link << ") on red at " << v_now << " m/s (" << was.distance << " m ahead at the last step, "
          << (veh.mode == Mode::kHandedOver ? "SUMO's model" : "racer") << " driving)"
          << (driver_counts_.red_light_violations == kViolationsReported ? "; further ones are counted, not shown" : "");
      options_.warn(msg.str());
    }
  }
  veh.signal = std::move(signal);
}

void Controller::teleported(const std::string& id) {
  const auto it = index_of_id_.find(id);
  if (it != index_of_id_.end()) vehicles_[it->second].signal = {};
}

double Controller::signal_speed_cap(const ControlledVehicle& veh) const {
  const char c = veh.signal.state;
  const bool red = red_signal(c);
  const bool yellow = c == 'y' || c == 'Y';
  if (!(red || yellow) || !std::isfinite(veh.signal.distance)) return std::numeric_limits<double>::infinity();
  // The fastest next speed from which the car, moving v dt in the step and then braking at its
  // vType's decel, stops before the line: v dt + v^2 / (2 b) = d.
  const double b = std::max(0.1, std::abs(veh.decel_max)), dt = options_.dt, d = std::max(0.0, veh.signal.distance);
  const double v_stop = -b * dt + std::sqrt(b * b * dt * dt + 2.0 * b * d);
  // Yellow: stop where the car can at its decel, else pass (SUMO's rule for its own cars). Red: stop
  // (braking harder where it must, as SUMO's speed-mode bit 4 would).
  if (yellow && veh.state.v - b * dt > v_stop) return std::numeric_limits<double>::infinity();
  return v_stop;
}

InterventionCause Controller::cause_of(SumoBackend& api, const ControlledVehicle& veh, double v_now, double now,
                                      const std::string& leader_now, const std::string& lane_before) const {
  using C = InterventionCause;
  if (api.stopped(veh.id)) return C::kScheduledStop;
  if (now - veh.added_at < kCauseWindowS) return C::kInsertion;
  const bool lane_change = now - veh.lane_changed_at <= kCauseWindowS;
  // The leader's lane: known when racer drives it, else one read (bounded steps only).
  const auto on_junction = [&] {
    if (internal_lane(veh.lane) || internal_lane(lane_before)) return true;
    if (leader_now.empty()) return false;
    if (veh.leader_slot < vehicles_.size() && vehicles_[veh.leader_slot].id == leader_now) {
      return internal_lane(vehicles_[veh.leader_slot].lane);
    }
    return internal_lane(api.lane_id(leader_now));
  };
  // Did the issued step's leader explain SUMO's speed? (veh.state is still the issued step's.)
  bool explained = false;
  if (!veh.leader.empty()) {
    try {
      const double v_follow =
          api.follow_speed(veh.id, veh.last_speed, veh.state.s - veh.min_gap, veh.state.vl, veh.leader);
      explained = v_now >= v_follow - kLeaderExplainsTolerance;
    } catch (const std::exception&) {
      explained = true;  // the leader has left the network since: its gap was what SUMO saw
    }
  }
  if (explained) {
    if (lane_change) return C::kOwnLaneChange;
    if (now - veh.cut_in_at <= kCauseWindowS) return C::kCutIn;
    if (on_junction()) return C::kMergeOrJunction;
    return C::kCarFollowing;
  }
  if (on_junction()) return C::kMergeOrJunction;
  const SignalReading& signal = veh.signal;  // (this reading's)
  if (std::isfinite(signal.distance) && stopping_signal(signal.state) && (veh.leader.empty() || signal.distance <= veh.state.s)) {
    return C::kSignal;
  }
  if (lane_change) return C::kOwnLaneChange;
  return C::kRoadAhead;
}

void Controller::hand_over(SumoBackend& api, ControlledVehicle& veh, bool gap_too_short) {
  const bool entering = veh.mode != Mode::kHandedOver;
  if (!entering && gap_too_short == veh.guarded_handover) return;
  if (entering) {
    veh.mode = Mode::kHandedOver;
    ++driver_counts_.handovers;
  }
  veh.guarded_handover = gap_too_short;
  if (gap_too_short) {
    // Closer than the model was ever trained: the guard stays on. SUMO's safe speed with the
    // layer's braking bounds the car, whatever the user's model of its vType would do (which
    // need not be collision-free: an IDM, or a type that may brake less than the cut-in needs).
    api.set_type(veh.id, guard_of(veh));
    api.set_speed_mode(veh.id, kGuardSpeedMode);
  } else {
    api.set_type(veh.id, veh.own_type);
    api.set_speed(veh.id, -1.0);
    api.set_speed_mode(veh.id, kSpeedModeSumo);
  }
}

void Controller::take_back(SumoBackend& api, ControlledVehicle& veh) {
  api.set_type(veh.id, guard_of(veh));
  api.set_speed_mode(veh.id, kGuardSpeedMode);
  veh.take_back_pending = false;
  veh.guarded_handover = false;
}

void Controller::compute_recurrent(std::span<ControlledVehicle* const> vehicles) {
  const auto t_finish = std::chrono::steady_clock::now();
  finish_state_advance();
  step_seconds_.wait += seconds_since(t_finish);
  const std::size_t n = vehicles.size(), calls = n + zone_of_.size();
  current_.resize(calls);
  states_.resize(n);
  read_states_.resize(calls);
  windows_.clear();
  start_states_.clear();
  const std::size_t state_size = model_->recurrent_size();  // (a virtual call: once, not per vehicle)
  for (std::size_t i = 0; i < n; ++i) {
    ControlledVehicle& veh = *vehicles[i];
    if (veh.recurrent.size() != state_size) {
      veh.recurrent.assign(state_size, 0.0);
      veh.recurrent_started = false;
    }
    current_[i] = fed(veh.history.latest());
    states_[i] = veh.recurrent.data();
    read_states_[i] = states_[i];
    if (!veh.recurrent_started) {
      // The warm-up: the state the model has after reading the window's rows before the current one.
      windows_.resize(windows_.size() + history_length_);
      CfState* w = windows_.data() + windows_.size() - history_length_;
      veh.history.window(w);
      feed(std::span<CfState>(w, history_length_));
      start_states_.push_back(states_[i]);
      veh.recurrent_started = true;
    }
  }
  // A speed zone's virtual leader replaces the current state only, read from the vehicle's state.
  for (std::size_t j = 0; j < zone_of_.size(); ++j) {
    current_[n + j] = fed(vehicles[zone_of_[j]]->zone_state);
    read_states_[n + j] = states_[zone_of_[j]];
  }
  if (n == 0) return;
  if (!start_states_.empty()) model_->start_states(windows_, start_states_);
  model_->step_accelerations(current_, read_states_, accel_);
  // Only the next step reads the advanced states, so SUMO may move the vehicles meanwhile.
  if (advance_model_) {
    advance_total_ = n;
    advance_next_.store(0, std::memory_order_relaxed);  // (the launch below publishes it)
    advance_.start([this] {
      const auto t0 = std::chrono::steady_clock::now();
      advance_chunks(*advance_model_);
      advance_busy_s_ += seconds_since(t0);
    });
  } else {
    model_->advance_states(std::span<const CfState>(current_.data(), n), states_);
  }
}

void Controller::compute(std::span<ControlledVehicle* const> vehicles, std::span<double> commanded) {
  const std::size_t n = vehicles.size();
  // Windows 0..n-1: each vehicle's; then one more per vehicle in a speed zone, whose current state
  // is the zone's virtual leader (zone_of_[j] = the vehicle it belongs to).
  zone_of_.clear();
  for (std::size_t i = 0; i < n; ++i) {
    if (vehicles[i]->in_zone) zone_of_.push_back(i);
  }
  const std::size_t calls = n + zone_of_.size();
  accel_.resize(calls);
  const bool recurrent = model_->recurrent();
  if (recurrent) {
    compute_recurrent(vehicles);
  } else {
    windows_.resize(calls * history_length_);
    for (std::size_t j = 0; j < zone_of_.size(); ++j) {
      CfState* w = windows_.data() + (n + j) * history_length_;
      vehicles[zone_of_[j]]->history.window(w);
      w[history_length_ - 1] = vehicles[zone_of_[j]]->zone_state;
      feed(std::span<CfState>(w, history_length_));
    }
    for (std::size_t i = 0; i < n; ++i) {
      CfState* w = windows_.data() + i * history_length_;
      vehicles[i]->history.window(w);
      feed(std::span<CfState>(w, history_length_));
    }
    if (calls > 0) model_->acceleration_batch(windows_, accel_);
  }
  model_calls_ += n;
  if (calls > 0) ++inference_calls_;
  // The current states as fed, one per call: what the learned shares and the clamp counts read.
  std::span<const CfState> fed_now;
  if (recurrent) {
    fed_now = std::span<const CfState>(current_.data(), calls);
  } else {
    fed_now_.resize(calls);
    for (std::size_t c = 0; c < calls; ++c) fed_now_[c] = windows_[c * history_length_ + history_length_ - 1];
    fed_now = fed_now_;
  }
  shares_.resize(calls);
  if (calls > 0) model_->learned_shares(fed_now, shares_);  // one call for the batch
  // The spacing each applied command was computed for (the set-speed rule's fade reads it): the
  // leader's (or the free road's virtual one's, with the free-road rule off), or the zone's when
  // its command is the one applied.
  followed_s_.resize(n);
  for (std::size_t i = 0; i < n; ++i) followed_s_[i] = vehicles[i]->state.s;
  for (std::size_t j = 0; j < zone_of_.size(); ++j) {
    const std::size_t i = zone_of_[j];
    double& a = accel_[i];
    const double a_zone = accel_[n + j];
    if (std::isfinite(a) && (a_zone < a || !std::isfinite(a_zone))) {  // NaN from either releases
      a = a_zone;
      shares_[i] = shares_[n + j];  // the zone's command is the one applied: so is its share
      followed_s_[i] = vehicles[i]->zone_state.s;
    }
  }
  // One pass over the vehicles for what follows the model call (a pass costs cache misses per
  // vehicle at N = 1000, see bench_sumo).
  for (std::size_t i = 0; i < n; ++i) {
    ControlledVehicle& veh = *vehicles[i];
    // Count the vehicle-steps whose CURRENT state is outside the envelope: there the model answers
    // for a state it never saw, and a study's numbers are about the clamp as much as the model.
    // A vehicle without a leader reads a virtual one (controller.h), not a measured state.
    if (veh.has_leader) {
      const CfState& now = veh.state;
      const CfState& x = fed_now[i];
      if (x.s != now.s) ++clamped_.s;
      if (x.v != now.v) ++clamped_.v;
      if (x.r() != now.r()) ++clamped_.r;
      if (x.s != now.s || x.v != now.v || x.r() != now.r()) ++clamped_.any;
    }
    // Without a leader (the free-road rule off) the model followed a virtual one: free road.
    veh.driver = !veh.has_leader && !veh.in_zone ? Driver::kFreeRoad
                 : shares_[i] >= 0.5             ? Driver::kLearned
                                                 : Driver::kOwnPhysics;
    double a = accel_[i];
    if (options_.free_road_rule) {
      const SetSpeedCommand c = follow_under_set_speed(set_speed_control(veh), a, followed_s_[i], veh.state.v);
      a = c.a;
      if (c.set_speed_drives) veh.driver = Driver::kFreeRoad;
    }
    if (!std::isfinite(a)) {
      commanded[i] = std::numeric_limits<double>::quiet_NaN();
      veh.accel = a;
      continue;
    }
    // The speed the vehicle will have after the next step; spacing is SUMO's to integrate.
    double s = veh.state.s, v = veh.state.v;
    integrate_step(Integrator::kSumoEuler, options_.dt, a, veh.state.vl, veh.state.vl, s, v);
    veh.accel = a;
    commanded[i] = std::min(v, veh.speed_cap);
  }
}

// read: this step's state of one vehicle (speed read already): its lane's limit, leader and gap,
// a lower limit ahead, what an intervention's cause will read, last step's outcome, the per-vehicle
// statistics, then the state pushed onto its history under the leader-change rule.
void Controller::read(SumoBackend& api, ControlledVehicle& veh, double now) {
  CfState x;
  x.v = veh.state.v;
  // The lane's limit for this car (its speedFactor and the vType's maxSpeed included): what the
  // speed cap, the free road's virtual leader and (--set-speed road) the ACC's set speed read.
  const double allowed = api.allowed_speed(veh.id);
  veh.road_set_speed = allowed;
  if (options_.set_speed_from_road) x.set_speed = allowed;
  LeaderReading lead = api.leader(veh.id, options_.lookahead_m);
  // SUMO 1.15 now and then names a junction foe with a gap of -DBL_MAX (seen once in 185k
  // vehicle-steps of cross_demo): no distance to follow, so no leader this step.
  if (!lead.id.empty() && !(lead.gap_minus_min_gap > -kImplausibleGap)) lead = {};
  veh.has_leader = !lead.id.empty();
  if (veh.has_leader) {
    x.s = lead.gap_minus_min_gap + veh.min_gap;
    // The leader's slot from the last step, while it is the same car (no hash lookup; remove()
    // moves slots, so the id is compared).
    if (veh.leader_slot >= vehicles_.size() || vehicles_[veh.leader_slot].id != lead.id) {
      const auto it = index_of_id_.find(lead.id);
      veh.leader_slot = it == index_of_id_.end() ? vehicles_.size() : it->second;
    }
    const bool ours = veh.leader_slot < vehicles_.size() && vehicles_[veh.leader_slot].mode != Mode::kReleased;
    x.vl = ours ? vehicles_[veh.leader_slot].state.v : api.speed(lead.id);
  } else {
    x.s = options_.envelope.s_max;
    x.vl = allowed;
  }
  veh.speed_cap = options_.cap_at_speed_limit ? allowed : std::numeric_limits<double>::infinity();
  veh.in_zone = false;
  for (const SpeedZone& z : options_.zones) {
    if (x.v <= z.limit || api.road_id(veh.id) != z.approach_edge) continue;
    const double d = z.approach_edge_length - api.lane_position(veh.id);
    if (d < options_.lookahead_m && (!veh.in_zone || d < veh.zone_state.s)) {
      veh.in_zone = true;
      veh.zone_state = {std::max(d, 0.0), x.v, z.limit, x.set_speed};
    }
  }
  // What an intervention's cause reads: the lane (a change on the same edge is a lane change),
  // and a cut-in (a new leader closer than the last one, or than 50 m after none).
  std::string lane_before = api.lane_id(veh.id);
  if (lane_before != veh.lane) {
    if (!veh.lane.empty() && !internal_lane(veh.lane) && edge_of(lane_before) == edge_of(veh.lane)) veh.lane_changed_at = now;
    std::swap(lane_before, veh.lane);  // (lane_before: the issued step's lane from here on)
  }
  if (veh.added_at < 0) veh.added_at = now;
  if (veh.has_leader && lead.id != veh.leader && veh.history.size() > 0 &&
      x.s < (veh.leader.empty() ? std::min(50.0, veh.state.s) : veh.state.s - 1.0)) {
    veh.cut_in_at = now;
  }
  if (options_.read_signals) read_signal(api, veh, x.v, now);
  // Last step's command against the speed SUMO gave the vehicle: that step's class is known now.
  if (veh.check_command) {
    const bool bounded = std::abs(x.v - veh.commanded_speed) > kInterventionTolerance;
    count_outcome(veh, bounded, bounded ? cause_of(api, veh, x.v, now, lead.id, lane_before) : InterventionCause::kCarFollowing);
  }
  veh.check_command = false;
  // What racer drove, for the per-vehicle summary: realised deceleration, gaps, time to collision.
  ControlledStats& st = veh.stats;
  if (st.steps > 0) {
    const double a_real = (x.v - veh.last_speed) / options_.dt;
    st.min_accel_mps2 = std::min(st.min_accel_mps2, a_real);
    const bool hard = a_real < -kHardBrakeMps2;
    if (hard && !st.braking_hard) ++st.hard_brakes;
    st.braking_hard = hard;
  }
  if (st.first_time_s < 0) st.first_time_s = now;
  st.last_time_s = now;
  if (veh.has_leader) {
    st.min_gap_m = std::min(st.min_gap_m, x.s);
    const double closing = x.v - x.vl;
    if (closing > 1e-9) st.min_ttc_s = std::min(st.min_ttc_s, std::max(0.0, x.s) / closing);
  }
  ++st.steps;
  // The leader-change rule: the window the model reads follows the current leader ("" is the
  // virtual one of the free road, which a zone's window also starts from).
  const bool model_reads = veh.has_leader || veh.in_zone;
  veh.leader_changed = model_reads && veh.history.size() > 0 && lead.id != veh.leader;
  if (lead.id != veh.leader) veh.leader = std::move(lead.id);  // (no copy while the leader stays)
  veh.state = x;
  veh.last_speed = x.v;
  veh.history.push(x);
  if (veh.leader_changed) {
    veh.history.rebase_to_latest_leader(options_.dt);
    veh.recurrent_started = false;  // a recurrent state starts again from the rebased window
    ++st.leader_changes;
    ++leader_changes_;
  }
}

// decide: who drives the vehicle this step. A script, SUMO's model of its vType (hand-over), the
// free-road rule (nothing to follow) or the model (queued into batch_ for the one batched call).
void Controller::decide(SumoBackend& api, ControlledVehicle& veh) {
  const bool safety = options_.safety.on();
  const CfState& x = veh.state;
  const double allowed = veh.road_set_speed;
  const bool model_reads = veh.has_leader || veh.in_zone;
  ControlledStats& st = veh.stats;
  if (veh.take_back_pending) take_back(api, veh);
  if (veh.mode == Mode::kScripted) {
    veh.recurrent_started = false;  // (controller.h: a state is carried only while the model drives)
    veh.accel = (veh.scripted_speed - x.v) / options_.dt;
    veh.commanded_speed = veh.scripted_speed;
    api.set_speed(veh.id, veh.scripted_speed);
    return;
  }
  ++driver_counts_.vehicle_steps;
  if (safety && !defined_everywhere_) {  // (a model defined everywhere is not handed over for its state)
    const bool model_drives = veh.latch.update(policy_, x, hold_steps_);
    if (!model_drives) {
      hand_over(api, veh, veh.has_leader && policy_.gap_too_short(x));
      ++driver_counts_.handover_steps;
      veh.recurrent_started = false;
      veh.accel = std::numeric_limits<double>::quiet_NaN();
      veh.commanded_speed = std::numeric_limits<double>::quiet_NaN();
      if (veh.guarded_handover) {
        // The driver's part: back towards the set speed at the vType's own accel and decel (the
        // free-road rule), and SUMO's safe speed brakes it as the gap needs, until the gap is
        // back where the model may take over.
        veh.commanded_speed = std::min(free_road_speed(x.v, allowed, veh.accel_max, veh.decel_max, options_.free_road_gain,
                                                       options_.dt), veh.speed_cap);
        api.set_speed(veh.id, veh.commanded_speed);
      }
      return;
    }
    if (veh.mode == Mode::kHandedOver) {
      take_back(api, veh);
      veh.mode = Mode::kControlled;
    }
  }
  veh.free_road = !model_reads && options_.free_road_rule;
  if (veh.free_road) {
    ++st.free_road_steps;
    ++free_road_steps_;
    veh.recurrent_started = false;
    free_road_batch_.push_back(&veh);
  } else {
    batch_.push_back(&veh);
  }
}

// command: every queued command issued (the model's, computed, then the free-road rule's), capped
// at a light that says stop; a non-finite one releases its vehicle to SUMO.
void Controller::command(SumoBackend& api) {
  const bool safety = options_.safety.on();
  // The free-road rule's commands join the model's: the same guard, counts and setSpeed.
  for (ControlledVehicle* veh : free_road_batch_) {
    const double v_next = free_road_speed(veh->state.v, veh->road_set_speed, veh->accel_max, veh->decel_max,
                                          options_.free_road_gain, options_.dt);
    veh->accel = (v_next - veh->state.v) / options_.dt;
    veh->driver = Driver::kFreeRoad;
    batch_.push_back(veh);
    commanded_.push_back(std::min(v_next, veh->speed_cap));
  }
  for (std::size_t i = 0; i < batch_.size(); ++i) {
    ControlledVehicle& veh = *batch_[i];
    if (std::isnan(commanded_[i])) {
      veh.mode = Mode::kReleased;
      ++fallbacks_;
      ++driver_counts_.handover_steps;
      if (safety) api.set_type(veh.id, veh.own_type);
      api.set_speed(veh.id, -1.0);
      api.set_speed_mode(veh.id, kSpeedModeSumo);
      std::ostringstream msg;
      msg << "t=" << api.time() << " s: model gave a non-finite acceleration for vehicle '" << veh.id
          << "' (s=" << veh.state.s << " m, v=" << veh.state.v << " m/s, vl=" << veh.state.vl
          << " m/s); it is handed to SUMO's own car-following model for the rest of the run";
      options_.warn(msg.str());
      continue;
    }
    // A light that says stop caps every command (with --safety off SUMO's own red-light rule does
    // not hold a car that stands at the line: measured on cross_demo, racer's free-road creep from
    // standstill crossed on red 49 times in 1500 s under speed mode 24).
    if (const double v_signal = signal_speed_cap(veh); v_signal < commanded_[i]) {
      commanded_[i] = v_signal;
      veh.accel = (v_signal - veh.state.v) / options_.dt;
      veh.driver = Driver::kSignal;
    }
    ++driver_counts_.model_steps;  // racer's command (the model's or the free-road rule's) was issued
    veh.commanded_speed = commanded_[i];
    veh.check_command = true;  // SUMO's safe speed or (both modes) a traffic rule may change it: seen next reading
    api.set_speed(veh.id, commanded_[i]);
  }
}

void Controller::step(SumoBackend& api) {
  using Clock = std::chrono::steady_clock;
  const auto t_read = Clock::now();
  batch_.clear();
  free_road_batch_.clear();
  const double now = api.time();
  // Speeds first, so that a leader which is itself controlled costs no second call (over libtraci
  // every call is a round trip).
  for (auto& veh : vehicles_) {
    if (veh.mode != Mode::kReleased) veh.state.v = api.speed(veh.id);
  }
  for (auto& veh : vehicles_) {
    if (veh.mode == Mode::kReleased) {
      ++driver_counts_.vehicle_steps;
      ++driver_counts_.handover_steps;
      continue;
    }
    read(api, veh, now);
    decide(api, veh);
  }
  commanded_.resize(batch_.size());
  const auto t_model = Clock::now();
  compute(batch_, commanded_);
  const auto t_command = Clock::now();
  command(api);
  const auto t_end = Clock::now();
  auto seconds = [](Clock::duration d) { return std::chrono::duration<double>(d).count(); };
  step_seconds_.read += seconds(t_model - t_read);
  step_seconds_.model += seconds(t_command - t_model);
  step_seconds_.command += seconds(t_end - t_command);
}

}  // namespace racer::sumo
