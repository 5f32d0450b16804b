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
#include <thread>

#include "common/error.h"
#include "sim/backend.h"
#include "sim/process.h"

namespace racer::sumo {
namespace {

// The process may hold only one simulation per backend library (libsumo is a singleton; libtraci's
// connection is the "default" label). Sessions are used one after another, never concurrently.
class Backend final : public SumoBackend {
 public:
  ~Backend() override { close(); }
  std::string name() const override { return RACER_SUMO_BACKEND_NAME; }

  void start(const std::string& sumo_binary, const std::vector<std::string>& sumo_args,
             const std::string& log_file) override {
#ifdef RACER_SUMO_LIBTRACI
    // A dead socket peer must surface as an exception, not kill us with SIGPIPE.
    std::signal(SIGPIPE, SIG_IGN);
    // We spawn sumo ourselves (rather than Simulation::start, which backgrounds it through a
    // shell and retries for up to a minute) so that we know its pid, see it die at once when the
    // scenario is broken, and never leave it behind.
    const int port = free_tcp_port();
    std::vector<std::string> argv{require_executable(sumo_binary, "the sumo binary").string()};
    argv.insert(argv.end(), sumo_args.begin(), sumo_args.end());
    argv.push_back("--remote-port");
    argv.push_back(std::to_string(port));
    child_ = ChildProcess(argv, log_file);
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    while (!port_is_listening(port)) {
      if (!child_.alive()) {
        throw InputError("sumo exited while loading the scenario (status " +
                         std::to_string(child_.exit_status().value_or(-1)) + "):\n" + tail_of_file(log_file));
      }
      if (std::chrono::steady_clock::now() > deadline) {
        child_.terminate();
        throw InputError("sumo did not open its TraCI port within 30 s; log:\n" + tail_of_file(log_file));
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    try {
      api::Simulation::init(port, 2);
    } catch (const std::exception& e) {
      child_.terminate();
      throw InputError(std::string("cannot connect to sumo over TraCI: ") + e.what() + "\n" + tail_of_file(log_file));
    }
#else
    std::vector<std::string> argv{sumo_binary};
    argv.insert(argv.end(), sumo_args.begin(), sumo_args.end());
    try {
      api::Simulation::start(argv);
    } catch (const std::exception& e) {
      throw InputError(std::string("libsumo could not load the scenario (") + e.what() + "):\n" +
                       tail_of_file(log_file));
    }
#endif
    running_ = true;
  }

  void close() noexcept override {
    if (!running_) return;
    running_ = false;
    try {
      api::Simulation::close();
    } catch (...) {
      // Closing a simulation whose peer already died: nothing left to release but the process.
    }
#ifdef RACER_SUMO_LIBTRACI
    child_.wait_for(std::chrono::milliseconds(2000));
    child_.terminate();
#endif
  }
  bool running() const override { return running_; }

  void step() override { api::Simulation::step(); }
  double time() override { return api::Simulation::getTime(); }
  int min_expected_vehicles() override { return api::Simulation::getMinExpectedNumber(); }
  std::vector<std::string> vehicle_ids() override { return api::Vehicle::getIDList(); }
  std::vector<std::string> departed_ids() override { return api::Simulation::getDepartedIDList(); }
  std::vector<std::string> arrived_ids() override { return api::Simulation::getArrivedIDList(); }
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

  double speed(const std::string& id) override { return api::Vehicle::getSpeed(id); }
  double odometer(const std::string& id) override { return api::Vehicle::getDistance(id); }
  double lane_position(const std::string& id) override { return api::Vehicle::getLanePosition(id); }
  std::string road_id(const std::string& id) override { return api::Vehicle::getRoadID(id); }
  double min_gap(const std::string& id) override { return api::Vehicle::getMinGap(id); }
  double length(const std::string& id) override { return api::Vehicle::getLength(id); }
  double allowed_speed(const std::string& id) override { return api::Vehicle::getAllowedSpeed(id); }
  LeaderReading leader(const std::string& id, double lookahead_m) override {
    const auto r = api::Vehicle::getLeader(id, lookahead_m);
    return {r.first, r.second};
  }
  void set_speed(const std::string& id, double speed) override { api::Vehicle::setSpeed(id, speed); }
  void set_speed_mode(const std::string& id, int mode) override { api::Vehicle::setSpeedMode(id, mode); }
  std::string type_id(const std::string& id) override { return api::Vehicle::getTypeID(id); }
  void set_type(const std::string& id, const std::string& type_id) override { api::Vehicle::setType(id, type_id); }
  std::vector<std::string> detector_vehicle_ids(const std::string& detector) override {
    return api::InductionLoop::getLastStepVehicleIDs(detector);
  }

 private:
  bool running_ = false;
#ifdef RACER_SUMO_LIBTRACI
  ChildProcess child_;
#endif
};

}  // namespace

std::unique_ptr<SumoBackend> RACER_SUMO_FACTORY() { return std::make_unique<Backend>(); }

}  // namespace racer::sumo
