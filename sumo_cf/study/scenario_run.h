#pragma once
// `racer-sumo run`: racer's models drive the ACC cars of any SUMO scenario (a user's .sumocfg, or
// the built-in on-ramp road), everything else stays SUMO's.
//
// Who is driven. A fleet is a list of (vType, model): every vehicle that departs with one of the
// fleet's vTypes (also when the type was drawn from a vTypeDistribution the mapping names) is driven
// by that type's model from the step it departs to the step it arrives, one Controller per model
// (one batched inference call per model and step). Penetration without editing the scenario: with
// a share P and a source type T, a fleet entry whose type the scenario does not define becomes a
// copy of T (VehicleType.copy, so every parameter, the emission class and the car-following model
// SUMO falls back to are T's), and every departing vehicle of type T whose penetration_draw(id,
// seed) < P is switched to it (Vehicle.setType) and driven; the rest stay as they are. With a fleet
// of several makes (a catalog: --fleet), every make is such a target, and an equipped vehicle is
// switched to the one make_draw(id, seed, weights) picks (independent of the share, so a vehicle
// keeps its make at every penetration level). A penetration
// target may also be SUMO's ACC (a vType derived from T's XML with carFollowModel="ACC", the
// reference of a sweep): those vehicles are switched but SUMO drives them.
//
// Step length: the run uses the models' data step (meta.data.dt; 0.1 s for files that predate it),
// whatever the scenario's step, unless the caller forces one (then a model trained at another step
// is warned about). Without models it keeps the scenario's step.
//
// Lane changing stays SUMO's (LC2013, or the scenario's model) for controlled cars too. racer sets
// the speed mode (Controller: 0, every SUMO check off, so the command is exactly what the model
// wants) and never the lane-change mode, which stays SUMO's default 0b011001010101: strategic,
// cooperative, speed-gain and keep-right changes, each only where it does not conflict with others'
// safe gaps. Two consequences: a controlled car changes lanes as SUMO's own cars do (the gap check
// uses the car's actual speed, which racer commands), and the speed adjustments LC2013 asks for
// around a lane change (slowing to let a merging car in, or to fit into a gap) are replaced by the
// model's command, since setSpeed overrides them: racer's cars make room only by changing lanes,
// as an ACC that knows nothing of its neighbours would. The merge still happens when a gap opens; a
// car that reaches the end of an acceleration lane without one is stopped there by SUMO only when
// SUMO's safe speed bounds the command (the safety layer).
#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "control/safety.h"
#include "control/vehicle_state.h"
#include "eval/envelope.h"
#include "measure/trace.h"
#include "models/car_following_model.h"
#include "sim/session.h"
#include "study/fleet_driver.h"  // FleetEntry, RunVehicle, load_fleet_entry

namespace racer::sumo {

struct ScenarioRunOptions {
  std::filesystem::path sumocfg;
  std::vector<FleetEntry> fleet;
  // Penetration: share in [0, 1] of the departing vehicles of from_type switched to the fleet entries
  // the scenario does not define (the targets): one, or several makes (FleetEntry::make, each of a
  // catalog), one of which each equipped vehicle becomes by make_draw. share < 0: off.
  double share = -1.0;
  std::string from_type;
  std::uint64_t seed = 0;     // the penetration draw
  bool sumo_seed_set = false; // true: SUMO's seed is session.seed; false: the configuration's
  SessionOptions session;     // backend, sumo binary (configuration, step, seed filled in here)
  // The driver layer (control/safety.h): with sumo, every driven vType gets its guard (derived from
  // its own element: append_guard_vtype), SUMO's safe speed bounds every command and a car outside
  // its model's envelope is handed to SUMO's model of its own type.
  SafetyOptions safety;
  bool set_speed_from_road = true;  // ControllerOptions::set_speed_from_road
  double step_length_s = 0.0; // > 0: forced; 0: the models' data step (the scenario's without models)
  double end_s = -1.0;        // > 0: stop there instead of the configuration's end
  double warmup_s = 0.0;      // metrics["traffic"] counts trips departing / arriving after this
  // The gridlock rule: the run ends once vehicles stand in the network, none has moved (faster
  // than kGridlockSpeed), departed or arrived, and not all of them are parked at a stop of their
  // route (SumoBackend::network_stuck), for this long (checked every kGridlockCheckS simulated
  // seconds); <= 0: off. An empty network waiting for later departures is no gridlock. A run then ends at the configured end, --end,
  // no vehicle left to come, or this rule (metrics["ended_by"]).
  double gridlock_s = 300.0;
  // SUMO's teleports as the configuration sets them (false: never, --time-to-teleport -1).
  bool keep_configured_teleports = true;
  std::filesystem::path work_dir;  // OUT/sumo: derived scenario, SUMO's outputs, logs
  bool record_trajectories = false;  // per-step traces of the controlled vehicles
  int threads = 1;            // threads each fleet model's batched call may use (ControllerOptions::threads)
  bool subscriptions = true;  // libtraci: per-step reads through TraCI subscriptions (off: a round trip each)
  std::function<void(const std::string&)> warn;    // default: stderr
  std::function<void(const std::string&)> note;    // what racer decided (step length, ...); default: stderr
  std::function<void(double t, double end)> progress;  // every few hundred steps (the CLI's ETA line)
};

struct ScenarioRunResult {
  nlohmann::json metrics;
  std::string vehicles_csv;            // one row per vehicle (see run_vehicles_csv)
  std::vector<VehicleTrace> traces;    // controlled vehicles, when recorded
  std::size_t steps = 0;
  double wall_s = 0.0;  // the loop only (reading the scenario and starting SUMO excluded)
  double cpu_s = 0.0;   // this process's CPU time over the loop
};

inline constexpr double kGridlockSpeed = 0.1;   // m/s
inline constexpr double kGridlockCheckS = 10.0;  // s

ScenarioRunResult run_scenario(const ScenarioRunOptions& options);

}  // namespace racer::sumo
