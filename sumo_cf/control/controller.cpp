#include "control/controller.h"

#include <algorithm>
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

double free_road_speed(double v, double v_set, double accel_max, double decel_max, double gain, double dt) {
  const double a = std::clamp(gain * (v_set - v), -std::abs(decel_max), std::max(0.0, accel_max));
  double s = 0.0, v_next = v;
  integrate_step(Integrator::kSumoEuler, dt, a, v_set, v_set, s, v_next);
  return v_next;
}

Controller::Controller(const CarFollowingModel& model, ControllerOptions options)
    : model_(model.clone()), options_(std::move(options)) {
  if (!(options_.dt > 0.0)) throw InputError("the controller step must be > 0 s");
  h_ = static_cast<std::size_t>(std::max(1, model_->history_length()));
  options_.lookahead_m = std::max(options_.lookahead_m, options_.envelope.s_max);
  if (!options_.warn) {
    options_.warn = [](const std::string& message) { std::cerr << "racer-sumo: warning: " << message << "\n"; };
  }
}

void Controller::add(SumoBackend& api, const std::string& id, Mode mode) {
  if (has(id)) return;
  ControlledVehicle v;
  v.id = id;
  v.min_gap = api.min_gap(id);
  v.history = HistoryBuffer(h_);
  v.mode = mode;
  v.scripted_speed = api.speed(id);
  v.accel_max = api.accel(id);
  v.decel_max = api.decel(id);
  api.set_speed_mode(id, kSpeedModeNone);
  index_[id] = vehicles_.size();
  vehicles_.push_back(std::move(v));
}

void Controller::remove(const std::string& id) {
  auto it = index_.find(id);
  if (it == index_.end()) return;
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
          {"free_road_steps", free_road_steps_},
          {"leader_changes", leader_changes_},
          {"envelope_clamped", {{"s", clamped_.s}, {"v", clamped_.v}, {"r", clamped_.r}, {"any", clamped_.any}}},
          {"envelope_clamped_fraction", calls > 0 ? static_cast<double>(clamped_.any) / calls : 0.0}};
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
  v.mode = mode;
}

void Controller::compute(std::span<ControlledVehicle* const> vehicles, std::span<double> commanded) {
  const std::size_t n = vehicles.size();
  windows_.resize(n * h_);
  accel_.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    CfState* w = windows_.data() + i * h_;
    vehicles[i]->history.window(w);
    for (std::size_t k = 0; k < h_; ++k) w[k] = options_.envelope.clamp(w[k]);
    // Count the vehicle-steps whose CURRENT state is outside the envelope: there the model answers
    // for a state it never saw, and a study's numbers are about the clamp as much as the model.
    // A vehicle without a leader reads a virtual one (controller.h), not a measured state.
    if (!vehicles[i]->has_leader) continue;
    const CfState& now = vehicles[i]->state;
    const CfState& fed = w[h_ - 1];
    if (fed.s != now.s) ++clamped_.s;
    if (fed.v != now.v) ++clamped_.v;
    if (fed.r() != now.r()) ++clamped_.r;
    if (fed.s != now.s || fed.v != now.v || fed.r() != now.r()) ++clamped_.any;
  }
  model_calls_ += n;
  if (n > 0) {
    model_->acceleration_batch(windows_, accel_);
    ++inference_calls_;
  }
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
  batch_.clear();
  free_.clear();
  const double now = api.time();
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
    std::string leader = lead.id;
    if (veh.has_leader) {
      x.s = lead.gap_minus_min_gap + veh.min_gap;
      const auto it = index_.find(lead.id);
      x.vl = it != index_.end() && vehicles_[it->second].mode != Mode::kReleased ? vehicles_[it->second].state.v
                                                                                : api.speed(lead.id);
    } else {
      x.s = options_.envelope.s_max;
      x.vl = api.allowed_speed(veh.id);
    }
    const CfState measured = x;
    veh.speed_cap = options_.cap_at_speed_limit ? (veh.has_leader ? api.allowed_speed(veh.id) : x.vl)
                                                : std::numeric_limits<double>::infinity();
    bool zone_leader = false;
    for (const SpeedZone& z : options_.zones) {
      if (x.v <= z.limit || api.road_id(veh.id) != z.approach_edge) continue;
      const double d = z.approach_edge_length - api.lane_position(veh.id);
      if (d < (veh.has_leader ? x.s : options_.envelope.s_max)) {
        x.s = std::max(d, 0.0);
        x.vl = z.limit;
        zone_leader = true;
        leader = "zone:" + z.approach_edge;  // a virtual leader of its own for the leader-change rule
      }
    }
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
      st.min_gap_m = std::min(st.min_gap_m, measured.s);
      const double closing = measured.v - measured.vl;
      if (closing > 1e-9) st.min_ttc_s = std::min(st.min_ttc_s, std::max(0.0, measured.s) / closing);
    }
    ++st.steps;
    const bool following = veh.has_leader || zone_leader;
    veh.leader_changed = following && veh.history.size() > 0 && leader != veh.leader;
    veh.leader = leader;
    veh.state = x;
    veh.last_speed = x.v;
    veh.history.push(x);
    if (veh.leader_changed) {
      veh.history.rebase_to_latest_leader(options_.dt);
      ++st.leader_changes;
      ++leader_changes_;
    }
    veh.free_road = !following && options_.free_road_rule;
    if (veh.mode == Mode::kScripted) {
      veh.accel = (veh.scripted_speed - x.v) / options_.dt;
      veh.commanded_speed = veh.scripted_speed;
      api.set_speed(veh.id, veh.scripted_speed);
    } else if (veh.free_road) {
      ++st.free_road_steps;
      ++free_road_steps_;
      free_.push_back(&veh);
    } else {
      batch_.push_back(&veh);
    }
  }
  commanded_.resize(batch_.size());
  compute(batch_, commanded_);
  for (ControlledVehicle* veh : free_) {
    const double v_next = free_road_speed(veh->state.v, veh->state.vl, veh->accel_max, veh->decel_max,
                                          options_.free_road_gain, options_.dt);
    veh->accel = (v_next - veh->state.v) / options_.dt;
    batch_.push_back(veh);
    commanded_.push_back(std::min(v_next, veh->speed_cap));
  }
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
}

}  // namespace racer::sumo
