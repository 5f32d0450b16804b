// One implementation of SumoBackend, compiled twice: without RACER_SUMO_LIBTRACI against libsumo
// (in-process), with it against libtraci (socket client). SUMO's headers pick their namespace from
// the LIBTRACI macro, which libtraci.h defines; everything else is identical source.
#ifdef RACER_SUMO_LIBTRACI
#include <libsumo/libtraci.h>
namespace api = libtraci;
#define RACER_SUMO_BACKEND_NAME "libtraci"
#define RACER_SUMO_FACTORY make_libtraci_backend
#else
#include <libsumo/libsumo.h>
namespace api = libsumo;
#define RACER_SUMO_BACKEND_NAME "libsumo"
#define RACER_SUMO_FACTORY make_libsumo_backend
#endif

#include <csignal>
#include <limits>
#include <unordered_map>

#include "common/error.h"
#include "sim/backend.h"
#include "sim/process.h"

namespace racer::sumo {
namespace {

// The process may hold only one simulation per backend library (libsumo is a singleton; libtraci's
// connection is the "default" label). Sessions are used one after another, never concurrently.
class Backend final : public SumoBackend {
 public:
  // A run that ends by an exception: SUMO's outputs will not be read, so do not wait on them.
  ~Backend() override { close(std::chrono::milliseconds(2000)); }
  std::string name() const override { return RACER_SUMO_BACKEND_NAME; }

  void start(const SumoStart& start) override {
#ifdef RACER_SUMO_LIBTRACI
    // A dead socket peer must surface as an exception, not kill us with SIGPIPE.
    std::signal(SIGPIPE, SIG_IGN);
    // We spawn sumo ourselves (rather than Simulation::start, which backgrounds it through a
    // shell and retries for up to a minute) so that we know its pid, see it die at once when the
    // scenario is broken, check that the TraCI peer is this very process, and never leave it behind.
    std::vector<std::string> argv{require_executable(start.binary, "the sumo binary").string()};
    argv.insert(argv.end(), start.args.begin(), start.args.end());
    server_ = start_traci_server(argv, start.log_file, start.choose_port ? start.choose_port : free_tcp_port,
                                 std::chrono::seconds(30));
    try {
      // 127.0.0.1, where sumo listens (INADDR_ANY, IPv4 only), not whatever "localhost" resolves to.
      api::Simulation::init(server_.port, 2, "127.0.0.1");
    } catch (const std::exception& e) {
      server_.process.terminate();
      throw InputError(std::string("cannot connect to sumo over TraCI: ") + e.what() + "\n" +
                       tail_of_file(start.log_file));
    }
    running_ = true;
    if (!connected_to_process(server_.process.pid(), server_.port)) {
      close(std::chrono::milliseconds(0));
      throw InputError("the TraCI connection on port " + std::to_string(server_.port) +
                       " does not lead to the sumo racer started (another program holds the port)");
    }
#else
    std::vector<std::string> argv{start.binary};
    argv.insert(argv.end(), start.args.begin(), start.args.end());
    try {
      api::Simulation::start(argv);
    } catch (const std::exception& e) {
      throw InputError(std::string("libsumo could not load the scenario (") + e.what() + "):\n" +
                       tail_of_file(start.log_file));
    }
    running_ = true;
#endif
  }

  std::optional<int> close([[maybe_unused]] std::chrono::milliseconds exit_timeout) noexcept override {
    if (!running_) return std::nullopt;
    running_ = false;
    try {
      api::Simulation::close();
    } catch (...) {
      // Closing a simulation whose peer already died: nothing left to release but the process.
    }
#ifdef RACER_SUMO_LIBTRACI
    const auto status = server_.process.wait_for(exit_timeout);
    server_.process.terminate();
    return status;
#else
    return 0;
#endif
  }
  bool running() const override { return running_; }

#ifdef RACER_SUMO_LIBTRACI
  void step() override {
    api::Simulation::step();
    refresh_subscriptions();
  }
  // The simulation's own per-step values come with the step's answer too (a subscription of the
  // simulation domain), so a step costs one exchange plus the commands.
  double time() override { return sim_.valid ? sim_.time : api::Simulation::getTime(); }
  int min_expected_vehicles() override { return sim_.valid ? sim_.min_expected : api::Simulation::getMinExpectedNumber(); }
  std::vector<std::string> departed_ids() override { return sim_.valid ? sim_.departed : api::Simulation::getDepartedIDList(); }
  std::vector<std::string> arrived_ids() override { return sim_.valid ? sim_.arrived : api::Simulation::getArrivedIDList(); }
  std::vector<std::string> teleported_ids() override {
    return sim_.valid ? sim_.teleported : api::Simulation::getStartingTeleportIDList();
  }
#else
  void step() override { api::Simulation::step(); }
  double time() override { return api::Simulation::getTime(); }
  int min_expected_vehicles() override { return api::Simulation::getMinExpectedNumber(); }
  std::vector<std::string> departed_ids() override { return api::Simulation::getDepartedIDList(); }
  std::vector<std::string> arrived_ids() override { return api::Simulation::getArrivedIDList(); }
  std::vector<std::string> teleported_ids() override { return api::Simulation::getStartingTeleportIDList(); }
#endif
  std::vector<std::string> vehicle_ids() override { return api::Vehicle::getIDList(); }
  bool network_stuck(double min_speed) override {
    bool waiting = false;  // a vehicle that stands without a stop to stand at
    for (const auto& id : api::Vehicle::getIDList()) {
      if (api::Vehicle::getSpeed(id) > min_speed) return false;
      waiting = waiting || (api::Vehicle::getStopState(id) & 1) == 0;
    }
    return waiting;
  }
  std::vector<CollisionReading> collisions() override {
    std::vector<CollisionReading> out;
#ifndef RACER_SUMO_LIBTRACI
    for (const auto& c : api::Simulation::getCollisions()) out.push_back({c.collider, c.victim});
#endif
    return out;
  }
  bool reports_collisions() const override {
#ifdef RACER_SUMO_LIBTRACI
    return false;
#else
    return true;
#endif
  }

#ifdef RACER_SUMO_LIBTRACI
  void set_subscriptions(bool on) override {
    subscriptions_ = on;
    cache_.clear();
    sim_.valid = false;
  }
  double speed(const std::string& id) override {
    if (Values* c = cached(id); c && c->has(kSpeed)) return c->speed;
    const double v = api::Vehicle::getSpeed(id);
    want(id, kSpeed, 0.0);
    return v;
  }
  double allowed_speed(const std::string& id) override {
    if (Values* c = cached(id); c && c->has(kAllowed)) return c->allowed;
    const double v = api::Vehicle::getAllowedSpeed(id);
    want(id, kAllowed, 0.0);
    return v;
  }
  LeaderReading leader(const std::string& id, double lookahead_m) override {
    if (Values* c = cached(id); c && c->has(kLeader) && c->lookahead == lookahead_m) return c->leader;
    auto r = api::Vehicle::getLeader(id, lookahead_m);
    want(id, kLeader, lookahead_m);
    return {std::move(r.first), r.second};
  }
  std::string lane_id(const std::string& id) override {
    if (Values* c = cached(id); c && c->has(kLane)) return c->lane;
    std::string lane = api::Vehicle::getLaneID(id);
    want(id, kLane, 0.0);
    return lane;
  }
#else
  void set_subscriptions(bool) override {}
  std::string lane_id(const std::string& id) override { return api::Vehicle::getLaneID(id); }
  double speed(const std::string& id) override { return api::Vehicle::getSpeed(id); }
  double allowed_speed(const std::string& id) override { return api::Vehicle::getAllowedSpeed(id); }
  LeaderReading leader(const std::string& id, double lookahead_m) override {
    auto r = api::Vehicle::getLeader(id, lookahead_m);
    return {std::move(r.first), r.second};
  }
#endif
  double odometer(const std::string& id) override { return api::Vehicle::getDistance(id); }
  bool stopped(const std::string& id) override { return (api::Vehicle::getStopState(id) & 1) != 0; }
  SignalReading next_signal(const std::string& id) override {
    const auto tls = api::Vehicle::getNextTLS(id);
    if (tls.empty()) return {};
    return {tls.front().id, tls.front().tlIndex, tls.front().dist, tls.front().state};
  }
  double follow_speed(const std::string& id, double speed, double gap, double leader_speed, const std::string& leader) override {
    return api::Vehicle::getFollowSpeed(id, speed, gap, leader_speed, api::Vehicle::getDecel(leader), leader);
  }
  double lane_position(const std::string& id) override { return api::Vehicle::getLanePosition(id); }
  std::string road_id(const std::string& id) override { return api::Vehicle::getRoadID(id); }
  double min_gap(const std::string& id) override { return api::Vehicle::getMinGap(id); }
  double length(const std::string& id) override { return api::Vehicle::getLength(id); }
  void set_speed(const std::string& id, double speed) override { api::Vehicle::setSpeed(id, speed); }
  void set_speed_mode(const std::string& id, int mode) override { api::Vehicle::setSpeedMode(id, mode); }
  std::vector<std::string> detector_vehicle_ids(const std::string& detector) override {
    return api::InductionLoop::getLastStepVehicleIDs(detector);
  }

  std::string type_id(const std::string& id) override { return api::Vehicle::getTypeID(id); }
  void set_type(const std::string& id, const std::string& type) override { api::Vehicle::setType(id, type); }
  void copy_type(const std::string& from, const std::string& to) override { api::VehicleType::copy(from, to); }
  std::vector<std::string> type_ids() override { return api::VehicleType::getIDList(); }
  double accel(const std::string& id) override { return api::Vehicle::getAccel(id); }
  double decel(const std::string& id) override { return api::Vehicle::getDecel(id); }
  std::string emission_class(const std::string& type) override { return api::VehicleType::getEmissionClass(type); }
  std::string vehicle_class(const std::string& type) override { return api::VehicleType::getVehicleClass(type); }
  std::string option(const std::string& name) override { return api::Simulation::getOption(name); }
  double end_time() override { return api::Simulation::getEndTime(); }

 private:
  bool running_ = false;
#ifdef RACER_SUMO_LIBTRACI
  TraciServer server_;

  // The subscription cache: what SUMO sent with the last step's answer, per vehicle.
  enum Var : unsigned { kSpeed = 1, kLeader = 2, kAllowed = 4, kLane = 8 };
  struct Values {
    unsigned present = 0;
    double speed = 0.0, allowed = 0.0, lookahead = -1.0;
    LeaderReading leader;
    std::string lane;
    bool has(Var v) const { return (present & v) != 0; }
  };
  struct Wanted {
    unsigned vars = 0;
    double lookahead = 0.0;
  };
  bool subscriptions_ = true;
  bool sim_subscribed_ = false;
  struct SimulationValues {
    bool valid = false;
    double time = 0.0;
    int min_expected = 0;
    std::vector<std::string> departed, arrived, teleported;
  } sim_;
  std::unordered_map<std::string, Values> cache_;
  std::unordered_map<std::string, Wanted> wanted_;

  Values* cached(const std::string& id) {
    if (!subscriptions_) return nullptr;
    auto it = cache_.find(id);
    return it == cache_.end() ? nullptr : &it->second;
  }

  // Adds `var` to the vehicle's subscription (one subscription per vehicle: SUMO replaces the
  // variable list on every subscribe, so the whole list is sent again).
  void want(const std::string& id, Var var, double lookahead) {
    if (!subscriptions_) return;
    Wanted& w = wanted_[id];
    if ((w.vars & var) && (var != kLeader || w.lookahead == lookahead)) return;
    w.vars |= var;
    if (var == kLeader) w.lookahead = lookahead;
    std::vector<int> vars;
    libsumo::TraCIResults params;
    if (w.vars & kSpeed) vars.push_back(libsumo::VAR_SPEED);
    if (w.vars & kAllowed) vars.push_back(libsumo::VAR_ALLOWED_SPEED);
    if (w.vars & kLane) vars.push_back(libsumo::VAR_LANE_ID);
    if (w.vars & kLeader) {
      vars.push_back(libsumo::VAR_LEADER);
      params[libsumo::VAR_LEADER] = std::make_shared<libsumo::TraCIDouble>(w.lookahead);
    }
    api::Vehicle::subscribe(id, vars, libsumo::INVALID_DOUBLE_VALUE, libsumo::INVALID_DOUBLE_VALUE, params);
  }

  // After a step: the new values of every subscribed vehicle (SUMO drops the subscriptions of
  // vehicles that left; so do we).
  void refresh_subscriptions() {
    cache_.clear();
    sim_.valid = false;
    if (!subscriptions_) return;
    if (!sim_subscribed_) {
      // From the next step on; this one's values come by round trip.
      api::Simulation::subscribe(std::vector<int>{libsumo::VAR_TIME, libsumo::VAR_MIN_EXPECTED_VEHICLES,
                                                  libsumo::VAR_DEPARTED_VEHICLES_IDS, libsumo::VAR_ARRIVED_VEHICLES_IDS,
                                                  libsumo::VAR_TELEPORT_STARTING_VEHICLES_IDS});
      sim_subscribed_ = true;
    } else {
      const libsumo::TraCIResults r = api::Simulation::getSubscriptionResults();
      unsigned got = 0;
      for (const auto& [var, value] : r) {
        if (var == libsumo::VAR_TIME) {
          if (const auto* d = dynamic_cast<const libsumo::TraCIDouble*>(value.get())) { sim_.time = d->value; got |= 1; }
        } else if (var == libsumo::VAR_MIN_EXPECTED_VEHICLES) {
          if (const auto* i = dynamic_cast<const libsumo::TraCIInt*>(value.get())) { sim_.min_expected = i->value; got |= 2; }
        } else if (var == libsumo::VAR_DEPARTED_VEHICLES_IDS) {
          if (const auto* l = dynamic_cast<const libsumo::TraCIStringList*>(value.get())) { sim_.departed = l->value; got |= 4; }
        } else if (var == libsumo::VAR_ARRIVED_VEHICLES_IDS) {
          if (const auto* l = dynamic_cast<const libsumo::TraCIStringList*>(value.get())) { sim_.arrived = l->value; got |= 8; }
        } else if (var == libsumo::VAR_TELEPORT_STARTING_VEHICLES_IDS) {
          if (const auto* l = dynamic_cast<const libsumo::TraCIStringList*>(value.get())) { sim_.teleported = l->value; got |= 16; }
        }
      }
      sim_.valid = got == 31;  // anything missing: the round trips answer
    }
    if (wanted_.empty()) return;
    const libsumo::SubscriptionResults all = api::Vehicle::getAllSubscriptionResults();
    for (auto it = wanted_.begin(); it != wanted_.end();) {
      const auto r = all.find(it->first);
      if (r == all.end()) {
        it = wanted_.erase(it);
        continue;
      }
      Values v;
      for (const auto& [var, value] : r->second) {
        if (var == libsumo::VAR_SPEED) {
          if (const auto* d = dynamic_cast<const libsumo::TraCIDouble*>(value.get())) { v.speed = d->value; v.present |= kSpeed; }
        } else if (var == libsumo::VAR_ALLOWED_SPEED) {
          if (const auto* d = dynamic_cast<const libsumo::TraCIDouble*>(value.get())) { v.allowed = d->value; v.present |= kAllowed; }
        } else if (var == libsumo::VAR_LANE_ID) {
          if (const auto* l = dynamic_cast<const libsumo::TraCIString*>(value.get())) { v.lane = l->value; v.present |= kLane; }
        } else if (var == libsumo::VAR_LEADER) {
          // libtraci 1.15 hands the (leader id, gap) pair over as a TraCIRoadPosition.
          if (const auto* p = dynamic_cast<const libsumo::TraCIRoadPosition*>(value.get())) {
            v.leader = {p->edgeID, p->pos};
            v.lookahead = it->second.lookahead;
            v.present |= kLeader;
          }
        }
      }
      cache_.emplace(it->first, v);
      ++it;
    }
  }
#endif
};

}  // namespace

std::unique_ptr<SumoBackend> RACER_SUMO_FACTORY() { return std::make_unique<Backend>(); }

}  // namespace racer::sumo
