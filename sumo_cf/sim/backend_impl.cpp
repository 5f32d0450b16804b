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
  TraciServer server_;
#endif
};

}  // namespace

std::unique_ptr<SumoBackend> RACER_SUMO_FACTORY() { return std::make_unique<Backend>(); }

}  // namespace racer::sumo
