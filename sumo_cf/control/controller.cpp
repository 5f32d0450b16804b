#include "control/controller.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <iostream>
#include <limits>
#include <sstream>

#include "common/error.h"
#include "eval/integrator.h"

namespace racer::sumo {
namespace {

constexpr int kSpeedModeNone = 0;       // no safety checks: the commanded speed is applied exactly
constexpr int kSpeedModeDefault = 31;   // SUMO's default: all checks (safe speed, accel/decel limits)

}  // namespace

Controller::Controller(const CarFollowingModel& model, ControllerOptions options)
    : model_(model.clone()), options_(std::move(options)) {
  if (!(options_.dt > 0.0)) throw InputError("the controller step must be > 0 s");
  if (options_.threads < 1) throw InputError("the controller needs at least one thread for the model");
  model_->set_threads(options_.threads);
  if (model_->recurrent() && options_.overlap_state_advance) {
    advance_model_ = model_->clone();
    advance_model_->set_threads(1);
  }
  h_ = static_cast<std::size_t>(std::max(1, model_->history_length()));
  options_.lookahead_m = std::max(options_.lookahead_m, options_.envelope.s_max);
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

void Controller::finish_state_advance() { advance_.wait(); }

void Controller::add(SumoBackend& api, const std::string& id, Mode mode) {
  if (has(id)) return;
  finish_state_advance();
  ControlledVehicle v;
  v.id = id;
  v.min_gap = api.min_gap(id);
  v.history = HistoryBuffer(h_);
  v.recurrent.assign(model_->recurrent_size(), 0.0);
  v.mode = mode;
  v.scripted_speed = api.speed(id);
  api.set_speed_mode(id, kSpeedModeNone);
  index_[id] = vehicles_.size();
  vehicles_.push_back(std::move(v));
}

void Controller::remove(const std::string& id) {
  auto it = index_.find(id);
  if (it == index_.end()) return;
  finish_state_advance();  // the advance in flight may be writing this vehicle's state
  const std::size_t i = it->second;
  index_.erase(it);
  if (i + 1 != vehicles_.size()) {
    vehicles_[i] = std::move(vehicles_.back());
    index_[vehicles_[i].id] = i;
  }
  vehicles_.pop_back();
}

nlohmann::json Controller::metrics_json() const {
  const double calls = static_cast<double>(model_calls_);
  return {{"fallbacks", fallbacks_},
          {"inference_calls", inference_calls_},
          {"model_calls", model_calls_},
          {"envelope_clamped", {{"s", clamped_.s}, {"v", clamped_.v}, {"r", clamped_.r}, {"any", clamped_.any}}},
          {"envelope_clamped_fraction", calls > 0 ? static_cast<double>(clamped_.any) / calls : 0.0},
          {"controller_seconds",
           {{"read", step_seconds_.read}, {"model", step_seconds_.model}, {"command", step_seconds_.command}}}};
}

const ControlledVehicle& Controller::vehicle(const std::string& id) const {
  auto it = index_.find(id);
  if (it == index_.end()) throw std::out_of_range("not a controlled vehicle: " + id);
  return vehicles_[it->second];
}

void Controller::set_scripted_speed(const std::string& id, double speed) {
  auto it = index_.find(id);
  if (it == index_.end()) throw std::out_of_range("not a controlled vehicle: " + id);
  vehicles_[it->second].scripted_speed = speed;
}

void Controller::set_mode(const std::string& id, Mode mode) {
  auto it = index_.find(id);
  if (it == index_.end()) throw std::out_of_range("not a controlled vehicle: " + id);
  auto& v = vehicles_[it->second];
  if (v.mode == Mode::kReleased) return;  // released for good (see controller.h)
  // A recurrent state is only carried while the model drives the vehicle (controller.h).
  if (v.mode != mode) v.recurrent_started = false;
  v.mode = mode;
}

void Controller::restart_state(const std::string& id) {
  auto it = index_.find(id);
  if (it == index_.end()) throw std::out_of_range("not a controlled vehicle: " + id);
  vehicles_[it->second].recurrent_started = false;
}

void Controller::compute_recurrent(std::span<ControlledVehicle* const> vehicles) {
  finish_state_advance();
  const std::size_t n = vehicles.size();
  current_.resize(n);
  states_.resize(n);
  read_states_.resize(n);
  windows_.clear();
  start_states_.clear();
  for (std::size_t i = 0; i < n; ++i) {
    ControlledVehicle& veh = *vehicles[i];
    if (veh.recurrent.size() != model_->recurrent_size()) {
      veh.recurrent.assign(model_->recurrent_size(), 0.0);
      veh.recurrent_started = false;
    }
    current_[i] = options_.envelope.clamp(veh.history.latest());
    states_[i] = veh.recurrent.data();
    read_states_[i] = states_[i];
    if (!veh.recurrent_started) {
      // The warm-up: the state the model has after reading the window's rows before the current one.
      windows_.resize(windows_.size() + h_);
      CfState* w = windows_.data() + windows_.size() - h_;
      veh.history.window(w);
      for (std::size_t k = 0; k < h_; ++k) w[k] = options_.envelope.clamp(w[k]);
      start_states_.push_back(states_[i]);
      veh.recurrent_started = true;
    }
  }
  if (n == 0) return;
  if (!start_states_.empty()) model_->start_states(windows_, start_states_);
  model_->step_accelerations(current_, read_states_, accel_);
  // Only the next step reads the advanced states, so SUMO may move the vehicles meanwhile.
  if (advance_model_) {
    advance_.start([this] { advance_model_->advance_states(current_, states_); });
  } else {
    model_->advance_states(current_, states_);
  }
}

void Controller::compute(std::span<ControlledVehicle* const> vehicles, std::span<double> commanded) {
  const std::size_t n = vehicles.size();
  accel_.resize(n);
  if (model_->recurrent()) {
    compute_recurrent(vehicles);
  } else {
    windows_.resize(n * h_);
    for (std::size_t i = 0; i < n; ++i) {
      CfState* w = windows_.data() + i * h_;
      vehicles[i]->history.window(w);
      for (std::size_t k = 0; k < h_; ++k) w[k] = options_.envelope.clamp(w[k]);
    }
    if (n > 0) model_->acceleration_batch(windows_, accel_);
  }
  for (std::size_t i = 0; i < n; ++i) {
    // Count the vehicle-steps whose CURRENT state is outside the envelope: there the model answers
    // for a state it never saw, and a study's numbers are about the clamp as much as the model.
    // A vehicle without a leader reads a virtual one (controller.h), not a measured state.
    if (!vehicles[i]->has_leader) continue;
    const CfState& now = vehicles[i]->state;
    const CfState& fed = model_->recurrent() ? current_[i] : windows_[i * h_ + h_ - 1];
    if (fed.s != now.s) ++clamped_.s;
    if (fed.v != now.v) ++clamped_.v;
    if (fed.r() != now.r()) ++clamped_.r;
    if (fed.s != now.s || fed.v != now.v || fed.r() != now.r()) ++clamped_.any;
  }
  model_calls_ += n;
  if (n > 0) ++inference_calls_;
  for (std::size_t i = 0; i < n; ++i) {
    ControlledVehicle& veh = *vehicles[i];
    const double a = accel_[i];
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

void Controller::step(SumoBackend& api) {
  using Clock = std::chrono::steady_clock;
  const auto t_read = Clock::now();
  batch_.clear();
  // Speeds first, so that a leader which is itself controlled costs no second call (over libtraci
  // every call is a round trip).
  for (auto& veh : vehicles_) {
    if (veh.mode != Mode::kReleased) veh.state.v = api.speed(veh.id);
  }
  for (auto& veh : vehicles_) {
    if (veh.mode == Mode::kReleased) continue;
    CfState x;
    x.v = veh.state.v;
    const LeaderReading lead = api.leader(veh.id, options_.lookahead_m);
    veh.has_leader = !lead.id.empty();
    veh.leader = lead.id;
    if (veh.has_leader) {
      x.s = lead.gap_minus_min_gap + veh.min_gap;
      const auto it = index_.find(lead.id);
      x.vl = it != index_.end() && vehicles_[it->second].mode != Mode::kReleased ? vehicles_[it->second].state.v
                                                                                : api.speed(lead.id);
    } else {
      x.s = options_.envelope.s_max;
      x.vl = api.allowed_speed(veh.id);
    }
    veh.speed_cap = options_.cap_at_speed_limit ? (veh.has_leader ? api.allowed_speed(veh.id) : x.vl)
                                                : std::numeric_limits<double>::infinity();
    for (const SpeedZone& z : options_.zones) {
      if (x.v <= z.limit || api.road_id(veh.id) != z.approach_edge) continue;
      const double d = z.approach_edge_length - api.lane_position(veh.id);
      if (d < (veh.has_leader ? x.s : options_.envelope.s_max)) {
        x.s = std::max(d, 0.0);
        x.vl = z.limit;
      }
    }
    veh.state = x;
    veh.history.push(x);
    if (veh.mode == Mode::kScripted) {
      veh.accel = (veh.scripted_speed - x.v) / options_.dt;
      veh.commanded_speed = veh.scripted_speed;
      api.set_speed(veh.id, veh.scripted_speed);
    } else {
      batch_.push_back(&veh);
    }
  }
  commanded_.resize(batch_.size());
  const auto t_model = Clock::now();
  compute(batch_, commanded_);
  const auto t_command = Clock::now();
  for (std::size_t i = 0; i < batch_.size(); ++i) {
    ControlledVehicle& veh = *batch_[i];
    if (std::isnan(commanded_[i])) {
      veh.mode = Mode::kReleased;
      ++fallbacks_;
      api.set_speed(veh.id, -1.0);
      api.set_speed_mode(veh.id, kSpeedModeDefault);
      std::ostringstream msg;
      msg << "t=" << api.time() << " s: model gave a non-finite acceleration for vehicle '" << veh.id
          << "' (s=" << veh.state.s << " m, v=" << veh.state.v << " m/s, vl=" << veh.state.vl
          << " m/s); it is handed to SUMO's own car-following model for the rest of the run";
      options_.warn(msg.str());
      continue;
    }
    veh.commanded_speed = commanded_[i];
    api.set_speed(veh.id, commanded_[i]);
  }
  const auto t_end = Clock::now();
  auto seconds = [](Clock::duration d) { return std::chrono::duration<double>(d).count(); };
  step_seconds_.read += seconds(t_model - t_read);
  step_seconds_.model += seconds(t_command - t_model);
  step_seconds_.command += seconds(t_end - t_command);
}

}  // namespace racer::sumo
