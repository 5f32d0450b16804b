#pragma once
// One SUMO run: the command line racer always uses, the backend that executes it, and the
// collision log read back afterwards. Construction-to-close is one simulation; the destructor
// closes it (and, over libtraci, stops and reaps the sumo process) on every path.
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "sim/backend.h"

namespace racer::sumo {

enum class BackendKind { kLibsumo, kLibtraci };
BackendKind parse_backend(const std::string& name);  // "libsumo" | "libtraci"; InputError otherwise
std::string to_string(BackendKind kind);
std::unique_ptr<SumoBackend> make_backend(BackendKind kind);

struct SessionOptions {
  BackendKind backend = BackendKind::kLibsumo;
  std::string sumo_binary = "sumo";  // libtraci: what is spawned (e.g. sumo-gui); libsumo: argv[0] only
  // sumo-gui (a binary named sumo-gui*, libtraci only) starts the run on its own (--start) and quits
  // at its end (--quit-on-end) unless kept open for the user to look at the final state; close()
  // then waits until the user closes the window, since SUMO writes its outputs only as it exits.
  bool keep_gui_open = false;
  // sumo-gui's --delay, so a person can follow the run: ms of wall time per simulated second (measured
  // on 1.15, whatever the step length), 1000 = real time, 0 = as fast as it can.
  double gui_delay_ms = 0.0;
  std::function<void(const std::string&)> notice;  // what racer waits for; default: "racer-sumo: ..." on stderr
  std::function<int()> choose_traci_port;          // libtraci; empty: free_tcp_port (tests inject others)
  double step_length_s = 0.1;        // SUMO's default is 1 s: always pass it
  int seed = 42;
  bool set_seed = true;  // false: SUMO keeps the configuration's seed (a user scenario run without --seed)
  // Either a SUMO configuration (-c; a user's scenario, as sim/user_scenario.h derives it) or the
  // network and its route and additional files.
  std::filesystem::path config_file;
  std::filesystem::path net_file;
  std::vector<std::filesystem::path> route_files;
  std::vector<std::filesystem::path> additional_files;
  std::filesystem::path work_dir;  // logs and the collision output go here
  // Where SUMO writes the collisions, the trip records and its messages ("": in work_dir). A user's
  // configuration that names them keeps its files (redirected into racer's output folder).
  std::filesystem::path collision_file, tripinfo_file, log_file;
  std::vector<std::string> extra_args;
  // Teleports: off (racer's own roads: a jam stays a jam, measured as one) or the configuration's
  // (a user's scenario: --time-to-teleport as its author set it, SUMO's 300 s by default; a
  // scenario whose jams SUMO resolves by teleporting is not the same scenario without them).
  bool keep_configured_teleports = false;
};

struct CollisionEvent {
  double time_s = 0.0;
  std::string collider, victim;
};

// One vehicle's trip as SUMO's tripinfo output records it, with the totals of its emissions device
// (every session equips every vehicle with one, so fuel and CO2 come from SUMO's own emission model
// and the vType's emissionClass). Vehicles still driving when the run ends are written too
// (--tripinfo-output.write-unfinished): arrived = false, distance and duration up to the end.
struct TripRecord {
  std::string id, vtype;
  double depart_s = 0.0, arrival_s = -1.0, duration_s = 0.0, route_length_m = 0.0, time_loss_s = 0.0;
  double waiting_time_s = 0.0;  // time spent (nearly) stopped, < 0.1 m/s
  int waiting_count = 0;        // how often it stopped
  bool arrived = false;
  double fuel = 0.0;  // SUMO's fuel_abs: mg, or ml when the scenario sets emissions.volumetric-fuel
  double co2_mg = 0.0;
  bool has_emissions = false;
};

class Session {
 public:
  // Starts SUMO; throws InputError with SUMO's message if the binary is missing or the scenario
  // does not load (within seconds, leaving no process behind).
  explicit Session(const SessionOptions& options);
  ~Session();
  Session(const Session&) = delete;
  Session& operator=(const Session&) = delete;

  SumoBackend& api() { return *backend_; }
  void step() { backend_->step(); }
  double time() { return backend_->time(); }
  double dt() const { return options_.step_length_s; }

  // Closes the simulation, waits until SUMO has closed its outputs, and returns the collisions it
  // logged: one event per colliding pair (SUMO repeats a pair every step they overlap; counted
  // once). Throws InputError naming the collision output if SUMO did not close it (it had to be
  // stopped, or exited with an error).
  std::vector<CollisionEvent> close();
  // After close(): every vehicle's trip (tripinfo), and whether fuel is in ml (volumetric) or mg.
  const std::vector<TripRecord>& trips() const { return trips_; }
  bool fuel_in_ml() const { return fuel_in_ml_; }
  // The emissionClass of every vType, read just before closing (copies made during the run too).
  const std::map<std::string, std::string>& emission_classes() const { return emission_classes_; }
  // The vClass of every vType (passenger, truck, ...), read with them: fuel compared class by class.
  const std::map<std::string, std::string>& vehicle_classes() const { return vehicle_classes_; }
  const std::filesystem::path& tripinfo_file() const { return tripinfo_file_; }

  // The full command line given to SUMO (for logs and reproducibility).
  const std::vector<std::string>& command_line() const { return args_; }

 private:
  SessionOptions options_;
  std::vector<std::string> args_;
  std::unique_ptr<SumoBackend> backend_;
  std::filesystem::path collision_file_, tripinfo_file_, log_file_;
  bool gui_ = false;
  bool closed_ = false;
  bool outputs_read_ = false;
  bool fuel_in_ml_ = false;
  std::optional<int> exit_status_;  // SUMO's, once close() has ended the run
  std::vector<CollisionEvent> collisions_;
  std::vector<TripRecord> trips_;
  std::map<std::string, std::string> emission_classes_;
  std::map<std::string, std::string> vehicle_classes_;
};

// Whether `binary` is SUMO's GUI (sumo-gui, by its file name).
bool is_sumo_gui(const std::string& binary);

// Collision events in a --collision-output file, one per pair.
std::vector<CollisionEvent> read_collision_output(const std::filesystem::path& path);

// The trips of a --tripinfo-output file (empty if it does not exist).
std::vector<TripRecord> read_tripinfo(const std::filesystem::path& path);

}  // namespace racer::sumo
