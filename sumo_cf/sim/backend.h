#pragma once
// The few SUMO calls racer needs, behind one interface. libsumo (in-process) and libtraci (socket
// client of a separate sumo/sumo-gui) share one C++ API in two namespaces; backend_impl.cpp is
// compiled once against each (libraries racer_sumo_libsumo and racer_sumo_libtraci), so the
// controller, scenarios and studies are written once and pick the backend at run time.
#include <chrono>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace racer::sumo {

// What getLeader answers. SUMO's gap EXCLUDES the follower's minGap (measured on 1.15: two cars
// 15 m apart bumper to bumper with minGap 2.5 report 12.5); callers add minGap back.
struct LeaderReading {
  std::string id;       // empty: no leader within the look-ahead
  double gap_minus_min_gap = -1.0;
};

// What getNextTLS says of the first traffic light on a vehicle's route: which light and which of
// its links, the distance to its stop line and its state for the vehicle ('r', 'y', 'G', ...).
struct SignalReading {
  std::string tls;  // empty: no traffic light ahead on the route
  int link = -1;
  double distance = std::numeric_limits<double>::infinity();
  char state = 'G';
};

struct CollisionReading {
  std::string collider, victim;
};

struct SumoStart {
  std::string binary;              // libtraci: the program started (sumo, sumo-gui); libsumo: argv[0] only
  std::vector<std::string> args;   // SUMO's command line without the binary; Session builds it
  std::string log_file;            // libtraci: sumo's stdout and stderr go here
  std::function<int()> choose_port;  // libtraci: the TraCI port to try next (empty: free_tcp_port)
};

class SumoBackend {
 public:
  virtual ~SumoBackend() = default;
  virtual std::string name() const = 0;  // "libsumo" | "libtraci"

  // Throws InputError (with SUMO's log) on failure.
  virtual void start(const SumoStart& start) = 0;
  // Ends the simulation; returns SUMO's exit status once it has closed its outputs, nullopt if it
  // had to be stopped first (its outputs are then incomplete). libsumo closes them in close()
  // (status 0); a sumo process when it exits, which close() waits up to `exit_timeout` for
  // (ChildProcess::kForever for a sumo-gui that stays open until the user closes its window).
  virtual std::optional<int> close(std::chrono::milliseconds exit_timeout) noexcept = 0;
  virtual bool running() const = 0;

  virtual void step() = 0;
  virtual double time() = 0;
  virtual int min_expected_vehicles() = 0;
  virtual std::vector<std::string> vehicle_ids() = 0;
  virtual std::vector<std::string> departed_ids() = 0;  // entered the network in the last step
  virtual std::vector<std::string> arrived_ids() = 0;   // left it in the last step
  virtual std::vector<std::string> teleported_ids() = 0;  // started a teleport in the last step
  // The gridlock rule's reading: vehicles are in the network, none drives faster than min_speed,
  // and not all of them are parked at a stop of their route (an idle taxi, a bus at its stop). One
  // read per vehicle, not subscribed: called every few simulated seconds only.
  virtual bool network_stuck(double min_speed) = 0;
  virtual std::vector<CollisionReading> collisions() = 0;  // this step; empty where unsupported
  // libsumo only: 1.15's TraCI answers getCollisions with an empty list even in a step where sumo
  // logs one (tried with libtraci), so over libtraci the collision output file is the only record.
  virtual bool reports_collisions() const = 0;

  // Over libtraci, the per-step reads below (speed, leader, allowed_speed) come from TraCI
  // subscriptions: the first read of a vehicle is a round trip that also subscribes it, later steps
  // read the values SUMO sent with the step's answer. Off: every read is a round trip (as before
  // subscriptions; bench/bench_run compares the two). libsumo ignores it.
  virtual void set_subscriptions(bool on) = 0;

  virtual double speed(const std::string& id) = 0;
  virtual double odometer(const std::string& id) = 0;  // distance driven since departure, m
  virtual double lane_position(const std::string& id) = 0;
  virtual std::string road_id(const std::string& id) = 0;  // the edge it is on
  virtual double min_gap(const std::string& id) = 0;
  virtual double length(const std::string& id) = 0;
  virtual double allowed_speed(const std::string& id) = 0;
  // The lane it is on; an internal lane of a junction starts with ':'. Over libtraci subscribed like
  // speed and leader (the controller reads it every step).
  virtual std::string lane_id(const std::string& id) = 0;
  // The next traffic light on its route (read every step: a red light passed is a violation), and,
  // read only where SUMO's safe speed changed a command (the cause of the intervention), the speed
  // SUMO's car-following model of the vehicle's current vType allows behind a leader
  // (Vehicle.getFollowSpeed; gap without minGap).
  virtual SignalReading next_signal(const std::string& id) = 0;
  virtual double follow_speed(const std::string& id, double speed, double gap_minus_min_gap, double leader_speed,
                              const std::string& leader) = 0;
  virtual LeaderReading leader(const std::string& id, double lookahead_m) = 0;
  // Whether it stands at a stop of its route (a bus stop, a taxi's pick-up, a parking place), where
  // SUMO holds it whatever it is commanded. Read only where a command was changed.
  virtual bool stopped(const std::string& id) = 0;
  virtual void set_speed(const std::string& id, double speed) = 0;  // -1 releases
  virtual void set_speed_mode(const std::string& id, int mode) = 0;

  // vTypes: the vehicle's type (the drawn member when its type came from a vTypeDistribution),
  // switching it (the safety guard's; a penetration study's copy), and copying a type under a new
  // id (penetration without editing the scenario).
  virtual std::string type_id(const std::string& id) = 0;
  virtual void set_type(const std::string& id, const std::string& type_id) = 0;
  virtual void copy_type(const std::string& from, const std::string& to) = 0;
  virtual std::vector<std::string> type_ids() = 0;
  virtual double accel(const std::string& id) = 0;  // the vType's maximum acceleration, m/s^2
  virtual double decel(const std::string& id) = 0;  // the vType's comfortable deceleration, m/s^2 (> 0)
  virtual std::string emission_class(const std::string& type) = 0;  // e.g. "HBEFA3/PC_G_EU4"
  virtual std::string vehicle_class(const std::string& type) = 0;   // SUMO's vClass, e.g. "passenger"

  // A SUMO option as SUMO resolved it (e.g. "step-length", "tripinfo-output"), and the end time.
  virtual std::string option(const std::string& name) = 0;
  virtual double end_time() = 0;

  virtual std::vector<std::string> detector_vehicle_ids(const std::string& detector) = 0;
};

std::unique_ptr<SumoBackend> make_libsumo_backend();   // in racer_sumo_libsumo
std::unique_ptr<SumoBackend> make_libtraci_backend();  // in racer_sumo_libtraci

}  // namespace racer::sumo
