// racer._racer.SumoController: racer-sumo run's driver in a user's own TraCI loop.
//
// The user's script owns SUMO (traci.start / libsumo.start, traci.simulationStep()); after every
// step it calls controller.step(). Everything racer does then is the C++ of `racer-sumo run`: the
// same FleetDriver (study/fleet_driver.h: who is driven, take-on, arrivals, teleports, traces),
// the same Controller per model (leaders, the envelope or support policy, the set-speed rule, the
// safety layer, the accounting) and the same metrics (driven_json). Only the SumoBackend differs:
// PyTraciBackend below calls the user's `traci` or `libsumo` Python module instead of libsumo's
// or libtraci's C++, so the two agree step for step (python/tests/test_sumo_controller.py).
//
// Per step the backend makes a fixed number of calls into Python (the simulation's departed,
// arrived and teleported lists, its time) and, with subscriptions (the socket's default), ONE
// getAllSubscriptionResults for every vehicle's speed, leader, lane, allowed speed and next traffic
// light; without them (libsumo's default, python/racer/sumo.py says why) one call per read. Plus
// one setSpeed per controlled vehicle, and what the controller reads only on rare steps (the
// cause of an intervention).
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string>
#include <unordered_map>
#include <unordered_set>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "common/error.h"
#include "control/controller.h"
#include "control/safety.h"
#include "sim/backend.h"
#include "sim/user_scenario.h"  // is_valid_sumo_id
#include "study/fleet_driver.h"

namespace py = pybind11;

namespace racer::python {
namespace {

using sumo::SumoBackend;

// TraCI's variable ids (the protocol's constants, traci.constants): what is subscribed.
constexpr int kVarSpeed = 0x40, kVarLaneId = 0x51, kVarLeader = 0x68, kVarNextTls = 0x70, kVarAllowedSpeed = 0xb7;

// SumoBackend over SUMO's Python `traci` (socket) or `libsumo` (in-process) module. The calls the
// controller makes every step are looked up once (bound functions), and the per-vehicle reads
// come from one getAllSubscriptionResults after each step (refresh()).
class PyTraciBackend final : public SumoBackend {
 public:
  explicit PyTraciBackend(py::object traci) : traci_(std::move(traci)) {
    vehicle_ = traci_.attr("vehicle");
    simulation_ = traci_.attr("simulation");
    vehicletype_ = traci_.attr("vehicletype");
    name_ = py::str(traci_.attr("__name__")).cast<std::string>();
    // The reads and the command of every controlled car and step, looked up once. With libsumo,
    // its SWIG functions themselves (libsumo._libsumo.vehicle_*, what libsumo.vehicle's static
    // methods call), one Python frame less per call; the public ones otherwise.
    py::object hot = vehicle_;
    std::string prefix;
    if (name_ == "libsumo") {
      try {
        py::object raw = py::module_::import("libsumo._libsumo");
        if (py::hasattr(raw, "vehicle_getSpeed") && py::hasattr(raw, "vehicle_getLeader") && py::hasattr(raw, "vehicle_setSpeed") &&
            py::hasattr(raw, "vehicle_getAllowedSpeed") && py::hasattr(raw, "vehicle_getLaneID")) {
          hot = raw;
          prefix = "vehicle_";
        }
      } catch (const py::error_already_set&) {
        // another libsumo layout: the public functions
      }
    }
    get_speed_ = hot.attr((prefix + "getSpeed").c_str());
    set_speed_ = hot.attr((prefix + "setSpeed").c_str());
    get_leader_ = hot.attr((prefix + "getLeader").c_str());
    get_allowed_ = hot.attr((prefix + "getAllowedSpeed").c_str());
    get_lane_ = hot.attr((prefix + "getLaneID").c_str());
    subscribe_ = vehicle_.attr("subscribe");
    subscribe_leader_ = vehicle_.attr("subscribeLeader");
    all_results_ = vehicle_.attr("getAllSubscriptionResults");
  }

  std::string name() const override { return "python:" + name_; }
  // The user's script starts, steps and closes SUMO; the driver never does.
  void start(const sumo::SumoStart&) override { throw std::logic_error("racer.sumo.Controller does not start SUMO: the script does"); }
  std::optional<int> close(std::chrono::milliseconds) noexcept override { return std::nullopt; }
  bool running() const override { return true; }
  void step() override { throw std::logic_error("racer.sumo.Controller does not step SUMO: call traci.simulationStep() and then controller.step()"); }

  // After the user's simulationStep: the step's subscription results, once for every vehicle.
  void refresh() {
    // The step's teleports, read once: vanished() needs them before the driver asks.
    teleported_ = strings(simulation_.attr("getStartingTeleportIDList")());
    in_transit_.insert(teleported_.begin(), teleported_.end());
    cache_.clear();
    if (!subscriptions_ || wanted_.empty()) return;
    const py::dict all = all_results_();
    for (auto it = wanted_.begin(); it != wanted_.end();) {
      const py::str key(it->first);
      if (!all.contains(key)) {
        it = wanted_.erase(it);  // it left the network: SUMO dropped its subscription
        continue;
      }
      const py::dict r = all[key];
      Values v;
      for (const auto& [var_obj, value] : r) {
        const int var = var_obj.cast<int>();
        if (var == kVarSpeed) {
          v.speed = value.cast<double>();
          v.present |= kSpeed;
        } else if (var == kVarAllowedSpeed) {
          v.allowed = value.cast<double>();
          v.present |= kAllowed;
        } else if (var == kVarLaneId) {
          v.lane = value.cast<std::string>();
          v.present |= kLane;
        } else if (var == kVarLeader) {
          v.leader = leader_of(value);
          v.lookahead = it->second.lookahead;
          v.present |= kLeader;
        } else if (var == kVarNextTls) {
          v.signal = signal_of(value);
          v.present |= kSignal;
        }
      }
      cache_.emplace(it->first, std::move(v));
      ++it;
    }
  }

  double time() override { return simulation_.attr("getTime")().cast<double>(); }
  int min_expected_vehicles() override { return simulation_.attr("getMinExpectedNumber")().cast<int>(); }
  std::vector<std::string> vehicle_ids() override { return strings(vehicle_.attr("getIDList")()); }
  std::vector<std::string> departed_ids() override { return strings(simulation_.attr("getDepartedIDList")()); }
  std::vector<std::string> arrived_ids() override {
    auto ids = strings(simulation_.attr("getArrivedIDList")());
    if (!extra_arrivals_.empty()) {
      const std::unordered_set<std::string> listed(ids.begin(), ids.end());
      for (auto& id : extra_arrivals_) {
        if (!listed.count(id)) ids.push_back(std::move(id));  // (those SUMO lists arrived this step anyway)
      }
      extra_arrivals_.clear();
    }
    for (const auto& id : ids) {
      py_ids_.erase(id);
      in_transit_.erase(id);  // (a teleport can end at the route's end)
    }
    return ids;
  }
  // Of the given vehicles, those that left the network without SUMO saying so: neither on the
  // road (getIDList lists the vehicles on it) nor in a teleport that started since their last
  // sighting. A script's traci.vehicle.remove is reported arrived in the step it was made in,
  // which the controller has already read.
  std::vector<std::string> vanished(const std::unordered_map<std::string, std::size_t>& driven) {
    const auto ids = vehicle_ids();
    const std::unordered_set<std::string> visible(ids.begin(), ids.end());
    for (auto it = in_transit_.begin(); it != in_transit_.end();) it = visible.count(*it) ? in_transit_.erase(it) : std::next(it);
    std::vector<std::string> out;
    for (const auto& [id, entry] : driven) {
      if (visible.count(id)) continue;
      if (in_transit_.count(id) && known(id)) continue;  // (a script may remove a car mid-teleport too)
      in_transit_.erase(id);
      out.push_back(id);
    }
    return out;
  }
  // Whether SUMO still knows the vehicle (in transit or on the road): one read that answers an
  // unknown id with TraCI's error.
  bool known(const std::string& id) {
    try {
      call(get_lane_, id);
      return true;
    } catch (py::error_already_set&) {
      return false;
    }
  }
  // Vehicles that left without SUMO listing them this step (the script removed them): the next
  // arrived_ids() adds them.
  void add_arrivals(std::vector<std::string> ids) { extra_arrivals_ = std::move(ids); }
  std::vector<std::string> teleported_ids() override { return teleported_; }
  bool network_stuck(double min_speed) override {
    bool waiting = false;
    for (const auto& id : vehicle_ids()) {
      if (get_speed_(id).cast<double>() > min_speed) return false;
      waiting = waiting || (vehicle_.attr("getStopState")(id).cast<int>() & 1) == 0;
    }
    return waiting;
  }
  std::vector<sumo::CollisionReading> collisions() override {
    std::vector<sumo::CollisionReading> out;
    for (const auto& c : simulation_.attr("getCollisions")()) {
      out.push_back({py::str(c.attr("collider")).cast<std::string>(), py::str(c.attr("victim")).cast<std::string>()});
    }
    return out;
  }
  bool reports_collisions() const override { return true; }

  void set_subscriptions(bool on) override {
    subscriptions_ = on;
    cache_.clear();
  }
  double speed(const std::string& id) override {
    if (const Values* c = cached(id); c && c->has(kSpeed)) return c->speed;
    const double v = call(get_speed_, id).cast<double>();
    want(id, kSpeed, 0.0);
    return v;
  }
  double allowed_speed(const std::string& id) override {
    if (const Values* c = cached(id); c && c->has(kAllowed)) return c->allowed;
    const double v = call(get_allowed_, id).cast<double>();
    want(id, kAllowed, 0.0);
    return v;
  }
  sumo::LeaderReading leader(const std::string& id, double lookahead_m) override {
    if (const Values* c = cached(id); c && c->has(kLeader) && c->lookahead == lookahead_m) return c->leader;
    auto r = leader_of(call(get_leader_, id, lookahead_m));
    want(id, kLeader, lookahead_m);
    return r;
  }
  std::string lane_id(const std::string& id) override {
    if (const Values* c = cached(id); c && c->has(kLane)) return c->lane;
    std::string lane = call(get_lane_, id).cast<std::string>();
    want(id, kLane, 0.0);
    return lane;
  }
  double odometer(const std::string& id) override { return vehicle_.attr("getDistance")(id).cast<double>(); }
  double lane_position(const std::string& id) override { return vehicle_.attr("getLanePosition")(id).cast<double>(); }
  std::string road_id(const std::string& id) override { return vehicle_.attr("getRoadID")(id).cast<std::string>(); }
  double min_gap(const std::string& id) override { return vehicle_.attr("getMinGap")(id).cast<double>(); }
  double length(const std::string& id) override { return vehicle_.attr("getLength")(id).cast<double>(); }
  sumo::SignalReading next_signal(const std::string& id) override {
    if (const Values* c = cached(id); c && c->has(kSignal)) return c->signal;
    const auto r = signal_of(vehicle_.attr("getNextTLS")(id));
    want(id, kSignal, 0.0);
    return r;
  }
  double follow_speed(const std::string& id, double speed, double gap, double leader_speed, const std::string& leader) override {
    const double leader_decel = vehicle_.attr("getDecel")(leader).cast<double>();
    return vehicle_.attr("getFollowSpeed")(id, speed, gap, leader_speed, leader_decel, leader).cast<double>();
  }
  bool stopped(const std::string& id) override { return (vehicle_.attr("getStopState")(id).cast<int>() & 1) != 0; }
  void set_speed(const std::string& id, double speed) override { call(set_speed_, id, speed); }
  void set_speed_mode(const std::string& id, int mode) override { vehicle_.attr("setSpeedMode")(id, mode); }

  std::string type_id(const std::string& id) override { return vehicle_.attr("getTypeID")(id).cast<std::string>(); }
  void set_type(const std::string& id, const std::string& type) override { vehicle_.attr("setType")(id, type); }
  void copy_type(const std::string& from, const std::string& to) override { vehicletype_.attr("copy")(from, to); }
  std::vector<std::string> type_ids() override { return strings(vehicletype_.attr("getIDList")()); }
  double accel(const std::string& id) override { return vehicle_.attr("getAccel")(id).cast<double>(); }
  double decel(const std::string& id) override { return vehicle_.attr("getDecel")(id).cast<double>(); }
  std::string emission_class(const std::string& type) override {
    return vehicletype_.attr("getEmissionClass")(type).cast<std::string>();
  }
  std::string vehicle_class(const std::string& type) override { return vehicletype_.attr("getVehicleClass")(type).cast<std::string>(); }
  std::string option(const std::string& name) override { return py::str(simulation_.attr("getOption")(name)).cast<std::string>(); }
  double end_time() override { return simulation_.attr("getEndTime")().cast<double>(); }
  std::vector<std::string> detector_vehicle_ids(const std::string& detector) override {
    return strings(traci_.attr("inductionloop").attr("getLastStepVehicleIDs")(detector));
  }

  // The guard of a controlled vType made at run time, for a script whose scenario has none
  // (SumoController's constructor says when): a copy of the type with the guard's parameters.
  void make_guard(const std::string& base, const std::string& guard, const sumo::SafetyOptions& safety, double dt) {
    copy_type(base, guard);
    vehicletype_.attr("setTau")(guard, safety.headway_s);
    vehicletype_.attr("setDecel")(guard, safety.decel);
    vehicletype_.attr("setEmergencyDecel")(guard, safety.decel);
    vehicletype_.attr("setAccel")(guard, safety.accel);
    vehicletype_.attr("setImperfection")(guard, 0.0);
    vehicletype_.attr("setActionStepLength")(guard, dt, true);
  }
  double step_length() { return simulation_.attr("getDeltaT")().cast<double>(); }
  int traffic_lights() { return traci_.attr("trafficlight").attr("getIDCount")().cast<int>(); }

 private:
  enum Var : unsigned { kSpeed = 1, kLeader = 2, kAllowed = 4, kLane = 8, kSignal = 16 };
  struct Values {
    unsigned present = 0;
    double speed = 0.0, allowed = 0.0, lookahead = -1.0;
    sumo::LeaderReading leader;
    sumo::SignalReading signal;
    std::string lane;
    bool has(Var v) const { return (present & v) != 0; }
  };
  struct Wanted {
    unsigned vars = 0;
    double lookahead = 0.0;
  };

  static std::vector<std::string> strings(const py::handle& seq) {
    std::vector<std::string> out;
    for (const auto& x : seq) out.push_back(x.cast<std::string>());
    return out;
  }
  // getLeader's answer: (id, gap) or, with traci's legacy setting, None for no leader.
  static sumo::LeaderReading leader_of(const py::handle& value) {
    if (value.is_none()) return {};
    const py::sequence pair = py::reinterpret_borrow<py::sequence>(value);
    return {pair[0].cast<std::string>(), pair[1].cast<double>()};
  }
  // getNextTLS's answer: ((tlsID, tlsIndex, distance, state), ...), the first light on the route.
  static sumo::SignalReading signal_of(const py::handle& value) {
    const py::sequence tls = py::reinterpret_borrow<py::sequence>(value);
    if (py::len(tls) == 0) return {};
    const py::sequence first = tls[0];
    const std::string state = first[3].cast<std::string>();
    return {first[0].cast<std::string>(), first[1].cast<int>(), first[2].cast<double>(), state.empty() ? 'G' : state[0]};
  }
  // The hot calls: f(id) or f(id, x) by vectorcall (no argument tuple), with the id's Python str
  // made once per vehicle (dropped when it arrives).
  PyObject* py_id(const std::string& id) {
    auto it = py_ids_.find(id);
    if (it == py_ids_.end()) it = py_ids_.emplace(id, py::str(id)).first;
    return it->second.ptr();
  }
  py::object call(const py::object& f, const std::string& id) {
    PyObject* args[1] = {py_id(id)};
    PyObject* r = PyObject_Vectorcall(f.ptr(), args, 1, nullptr);
    if (r == nullptr) throw py::error_already_set();
    return py::reinterpret_steal<py::object>(r);
  }
  py::object call(const py::object& f, const std::string& id, double x) {
    const py::float_ value(x);
    PyObject* args[2] = {py_id(id), value.ptr()};
    PyObject* r = PyObject_Vectorcall(f.ptr(), args, 2, nullptr);
    if (r == nullptr) throw py::error_already_set();
    return py::reinterpret_steal<py::object>(r);
  }
  const Values* cached(const std::string& id) const {
    if (!subscriptions_) return nullptr;
    const auto it = cache_.find(id);
    return it == cache_.end() ? nullptr : &it->second;
  }
  // Adds var to the vehicle's subscription from the next step on (SUMO adds the variables to the
  // ones it already sends; the leader's look-ahead is its own subscribe call).
  void want(const std::string& id, Var var, double lookahead) {
    if (!subscriptions_) return;
    Wanted& w = wanted_[id];
    if ((w.vars & var) && (var != kLeader || w.lookahead == lookahead)) return;
    w.vars |= var;
    if (var == kLeader) {
      w.lookahead = lookahead;
      subscribe_leader_(id, lookahead);
      return;
    }
    subscribe_(id, py::make_tuple(var == kSpeed ? kVarSpeed : var == kAllowed ? kVarAllowedSpeed : var == kLane ? kVarLaneId : kVarNextTls));
  }

  py::object traci_, vehicle_, simulation_, vehicletype_;
  py::object get_speed_, set_speed_, get_leader_, get_allowed_, get_lane_, subscribe_, subscribe_leader_, all_results_;
  std::string name_;
  bool subscriptions_ = true;
  std::unordered_map<std::string, Values> cache_;
  std::unordered_map<std::string, Wanted> wanted_;
  std::unordered_map<std::string, py::str> py_ids_;
  std::vector<std::string> extra_arrivals_;
  std::vector<std::string> teleported_;             // this step's starting teleports
  std::unordered_set<std::string> in_transit_;      // teleported, not seen on the road since
};

// A number as racer's messages write it: shortest form, no trailing zeros ("0.1", not "0.100000").
std::string num(double x) {
  std::ostringstream o;
  o << x;
  return o.str();
}

// The Python controller: the fleet (one entry per controlled vType), its driver and the backend.
class SumoController {
 public:
  SumoController(py::object traci, const std::vector<std::pair<std::string, std::string>>& control, const std::string& safety,
                 double share, const std::string& from_type, std::uint64_t seed, const std::string& set_speed,
                 bool record_trajectories, int threads, bool subscriptions, py::object warn)
      : api_(std::move(traci)), warn_(std::move(warn)) {
    if (control.empty()) throw InputError("", 0, "control", "give at least one vType and its model file: control={\"vType\": \"model.json\"}");
    if (set_speed != "road" && set_speed != "model") {
      throw InputError("", 0, "set_speed", "must be 'road' (the lane's desired speed, as racer-sumo run) or 'model' (the calibrated one), not '" + set_speed + "'");
    }
    if (threads < 1 || threads > 256) throw InputError("", 0, "threads", "must be 1..256");
    safety_.mode = sumo::parse_safety(safety);
    api_.set_subscriptions(subscriptions);
    const double dt = api_.step_length();
    if (safety_.on()) sumo::check_guard(safety_, dt);  // (as run: the guard is collision-free only then)
    const auto types = api_.type_ids();
    const std::set<std::string> defined(types.begin(), types.end());
    const std::string defined_text = [&] {
      std::string s;
      for (const auto& t : types) s += (s.empty() ? "" : ", ") + t;
      return s;
    }();
    sumo::DriverPlan plan;
    plan.dt = dt;
    plan.record_trajectories = record_trajectories;
    plan.penetration = share >= 0.0;
    plan.share = share;
    plan.from_type = from_type;
    plan.seed = seed;
    if (plan.penetration) {
      if (share > 1.0) throw InputError("", 0, "share", "must be in [0, 1]");
      if (!defined.count(from_type)) {
        throw InputError("", 0, "from_type", "the simulation has no vType '" + from_type + "' (it has: " + defined_text + ")");
      }
    }
    // Everything is checked and every model loaded before SUMO is changed (a copied type stays in
    // the simulation: a refused controller must leave none behind).
    fleet_.resize(control.size());
    std::set<std::string> seen;
    std::vector<std::string> new_types;
    for (std::size_t i = 0; i < control.size(); ++i) {
      const auto& [type, file] = control[i];
      if (!seen.insert(type).second) throw InputError("", 0, "control", "vType '" + type + "' is given twice");
      if (!sumo::is_valid_sumo_id(type)) {
        throw InputError("", 0, "control", "'" + type + "' is not a valid SUMO vType id (no spaces, nor any of | \\ ' \" ; , < > &)");
      }
      fleet_[i].entry = sumo::load_fleet_entry(type, file);
      const sumo::FleetEntry& e = fleet_[i].entry;
      if (e.data_step_known && std::abs(e.data_step_s - dt) > 1e-9) {
        say("model " + file + " was trained at a " + num(e.data_step_s) + " s step, the simulation steps " + num(dt) +
            " s: its history window means other times here (start SUMO with --step-length " + num(e.data_step_s) + ")");
      }
      if (defined.count(type)) {
        if (plan.penetration && type == from_type) throw InputError("", 0, "from_type", "'" + from_type + "' is also driven by a control entry of its own");
        plan.fleet_of_type[type] = i;
      } else if (plan.penetration) {
        if (!plan.targets.empty()) {
          throw InputError("", 0, "control", "with share, exactly one vType of control may be new (the penetration target); '" + type + "' is a second one");
        }
        new_types.push_back(type);
        plan.targets.push_back(i);
        plan.target_weights.push_back(1.0);
      } else {
        throw InputError("", 0, "control", "the simulation has no vType '" + type + "' (it has: " + defined_text +
                                               "); to drive a share of a type's vehicles as a new type, pass share= and from_type=");
      }
    }
    if (plan.penetration && plan.targets.empty()) {
      throw InputError("", 0, "share", "needs a vType in control that the simulation does not define, the new type its share becomes ("
                                           "every one given exists already; one made by an earlier racer.sumo.Controller stays until SUMO restarts: name another)");
    }
    for (const auto& t : new_types) api_.copy_type(from_type, t);  // the target: a copy of from_type
    const bool signals = api_.traffic_lights() > 0;
    for (auto& f : fleet_) {
      sumo::ControllerOptions co;
      co.dt = dt;
      co.envelope = f.entry.envelope;
      co.warn = [this](const std::string& m) { say(m); };
      co.safety = safety_;
      co.read_signals = signals;
      co.set_speed_from_road = set_speed == "road";
      co.threads = threads;
      if (safety_.on()) co.guard_types[f.entry.type] = guard_for(f.entry.type, dt);
      f.controller = std::make_unique<sumo::Controller>(*f.entry.model, co);
    }
    driver_ = std::make_unique<sumo::FleetDriver>(std::move(plan), fleet_);
  }
  // The driver refers to fleet_: the controller stays where it was made.
  SumoController(const SumoController&) = delete;
  SumoController& operator=(const SumoController&) = delete;

  // After every traci.simulationStep().
  void step() {
    check_step_time();
    api_.refresh();
    leave_removed_vehicles();
    driver_->after_step(api_);
    // A pair in contact is one collision however many steps it lasts (SUMO warns every step with
    // --collision.action warn), as racer-sumo run counts its collision file (Session::close).
    for (const auto& c : api_.collisions()) {
      if (!collided_.insert({c.collider, c.victim}).second) continue;
      ++collisions_;
      const auto& vehicles = driver_->record().vehicles;
      const auto controlled = [&](const std::string& id) {
        const auto it = vehicles.find(id);
        return it != vehicles.end() && it->second.controlled;
      };
      if (controlled(c.collider) || controlled(c.victim)) ++collisions_involving_;
    }
    raise_warn_error();
  }

  std::string metrics_json() {
    driver_->finish();
    nlohmann::json m = sumo::driven_json(*driver_);
    m["scenario"] = "python";
    m["backend"] = api_.name();
    m["dt_s"] = driver_->plan().dt;
    m["safety"] = sumo::to_string(safety_.mode);
    m["collisions"] = collisions_;
    m["collisions_involving_controlled"] = collisions_involving_;
    nlohmann::json fleet = nlohmann::json::array();
    for (const auto& f : fleet_) fleet.push_back(sumo::fleet_entry_json(f));
    m["fleet"] = std::move(fleet);
    if (driver_->plan().penetration) m["penetration"] = sumo::penetration_json(*driver_);
    m["warnings"] = unused_type_warnings();
    return m.dump();
  }

  std::string trajectories_csv() { return sumo::traces_csv(driver_->record().traces); }
  std::vector<std::string> controlled_ids() const {
    std::vector<std::string> out;
    for (const auto& f : fleet_) {
      for (const auto& v : f.controller->vehicles()) out.push_back(v.id);
    }
    std::sort(out.begin(), out.end());
    return out;
  }

 private:
  // One step() per SUMO step: a second call for the same step would drive and count it twice, a
  // missed one (or simulationStep(t) to a later time) would leave departures untaken and the
  // history with a gap. Both are the script's mistake and are said so.
  void check_step_time() {
    const double t = api_.time();
    const double dt = driver_->plan().dt;
    if (last_time_ == last_time_) {  // (not the first call)
      if (std::abs(t - last_time_) < 1e-9) {
        throw InputError("", 0, "step", "step() was called twice at t = " + num(t) + " s: call it once after every traci.simulationStep()");
      }
      if (std::abs(t - last_time_ - dt) > 1e-6) {
        throw InputError("", 0, "step", "SUMO moved from t = " + num(last_time_) + " to " + num(t) + " s since the last step(), not one " +
                                            num(dt) + " s step: call step() after every traci.simulationStep() (one step each)");
      }
    }
    last_time_ = t;
  }
  // A vehicle the script removed (traci.vehicle.remove) is reported arrived in the step it was
  // removed in, which step() has already read: every driven vehicle that vanished (off the road
  // and not teleporting: PyTraciBackend::vanished) leaves here, as an arrival would (one
  // getIDList per step).
  void leave_removed_vehicles() {
    const auto& fleet_of = driver_->record().fleet_of;  // (vehicle -> its fleet entry)
    if (!fleet_of.empty()) api_.add_arrivals(api_.vanished(fleet_of));
  }
  // run's warning for a type that drove nobody (a vTypeDistribution's id among them: SUMO gives
  // each vehicle one of its members' ids, which is what control names).
  std::vector<std::string> unused_type_warnings() const {
    std::vector<std::string> out;
    const sumo::DriverPlan& plan = driver_->plan();
    for (const auto& f : fleet_) {
      if (f.departed > 0) continue;
      const bool target = std::find(plan.targets.begin(), plan.targets.end(), static_cast<std::size_t>(&f - fleet_.data())) != plan.targets.end();
      out.push_back(target ? "no vehicle of type '" + plan.from_type + "' was switched to '" + f.entry.type + "' (" +
                                 std::to_string(driver_->record().candidates) + " departed with share " + num(plan.share) + ")"
                           : "control " + f.entry.type + ": no vehicle of this vType departed so far (a vTypeDistribution is driven by "
                                                         "naming its member vTypes, the ids traci.vehicle.getTypeID gives)");
    }
    return out;
  }
  // The guard vType of a controlled type: the one the scenario already has (racer-sumo run's
  // derived scenario, or a file the user added), else a copy made now with the guard's parameters.
  std::string guard_for(const std::string& type, double dt) {
    const std::string guard = type + "_guard";
    const auto types = api_.type_ids();
    if (std::find(types.begin(), types.end(), guard) == types.end()) api_.make_guard(type, guard, safety_, dt);
    return guard;
  }
  // racer's warnings go to the script's warn (or stderr). One that raises does not stop the
  // C++ step halfway (a batch partly commanded): its error is kept and raised once the step is done.
  void say(const std::string& m) {
    try {
      if (warn_.is_none()) {
        py::print("racer.sumo: warning:", m, py::arg("file") = py::module_::import("sys").attr("stderr"));
      } else {
        warn_(m);
      }
    } catch (py::error_already_set& e) {
      if (!warn_error_) warn_error_ = std::make_unique<py::error_already_set>(std::move(e));
    }
  }
  void raise_warn_error() {
    if (!warn_error_) return;
    auto e = std::move(warn_error_);
    throw std::move(*e);
  }

  // Declared before the driver (which refers to the fleet) and after the backend.
  PyTraciBackend api_;
  py::object warn_;
  sumo::SafetyOptions safety_;
  std::vector<sumo::FleetRuntime> fleet_;
  std::unique_ptr<sumo::FleetDriver> driver_;
  std::set<std::pair<std::string, std::string>> collided_;
  std::size_t collisions_ = 0, collisions_involving_ = 0;
  double last_time_ = std::numeric_limits<double>::quiet_NaN();
  std::unique_ptr<py::error_already_set> warn_error_;
};

}  // namespace

void bind_sumo(py::module_& m) {
  py::class_<SumoController>(m, "SumoController")
      .def(py::init<py::object, const std::vector<std::pair<std::string, std::string>>&, const std::string&, double,
                    const std::string&, std::uint64_t, const std::string&, bool, int, bool, py::object>(),
           py::arg("traci"), py::arg("control"), py::arg("safety"), py::arg("share"), py::arg("from_type"), py::arg("seed"),
           py::arg("set_speed"), py::arg("record_trajectories"), py::arg("threads"), py::arg("subscriptions"), py::arg("warn"))
      .def("step", &SumoController::step)
      .def("metrics_json", &SumoController::metrics_json)
      .def("trajectories_csv", &SumoController::trajectories_csv)
      .def("controlled_ids", &SumoController::controlled_ids);
}

}  // namespace racer::python
