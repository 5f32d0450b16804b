#pragma once
// The four studies racer-sumo runs on its own roads: a platoon behind a scripted leader, a ring
// road, a bottleneck road, a multi-lane motorway with an on-ramp. Each builds its scenario, starts a Session, drives the chosen vehicles with a Controller
// (or leaves them to SUMO: model == nullptr is the SUMO-alone baseline) and returns the recorded
// trajectories and the metrics JSON.
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "control/controller.h"
#include "control/safety.h"
#include "eval/envelope.h"
#include "measure/envelope_check.h"
#include "measure/trace.h"
#include "models/car_following_model.h"
#include "sim/scenario.h"
#include "sim/session.h"
#include "study/leader_profile.h"
#include "study/mixed.h"
#include "study/scenario_run.h"  // FleetEntry: the on-ramp's fleet of makes

namespace racer::sumo {

struct StudyCommon {
  SessionOptions session;              // backend, sumo binary, seed (net/routes are filled in)
  std::string netconvert = "netconvert";
  VehicleTypeSpec type;
  Envelope envelope;
  SafetyOptions safety;                // the driver layer (control/safety.h); off by default
  std::filesystem::path work_dir;      // scenario files and SUMO's logs
  bool record = true;                  // keep per-vehicle traces (off for benchmarks)
  std::function<void(const std::string&)> warn;  // controller warnings (default: stderr)
  // Mixed traffic (the penetration sweep): only the equipped vehicles are driven by the model (or,
  // with model == nullptr, by `type`, e.g. SUMO's ACC); the rest are humans (see study/mixed.h).
  // Traces then carry the role "controlled" (model), "equipped" (SUMO's `type`) or "human".
  MixedTraffic mixed;
  int threads = 1;  // threads one batched model call may use (ControllerOptions::threads)
  bool set_speed_from_road = true;  // ControllerOptions::set_speed_from_road
};

// The controller's options for a study: its step, the model's envelope, the warnings and the
// driver layer; with the layer on, the guard vType is written into the work folder and added to
// the session's additional files.
ControllerOptions controller_options(const StudyCommon& common, SessionOptions& session);
// Says plainly (common.warn, else stderr) where the scenario's equilibrium lies outside the
// model's envelope; returns metrics.json's "envelope_check".
nlohmann::json report_envelope_check(const EnvelopeCheck& check, const StudyCommon& common);
// A model drives in steps of the data it was trained on: InputError naming the file and
// meta.data.dt when the model file records a step other than the simulation's (files without one
// predate the field and pass).
void check_model_step(const nlohmann::json& meta, const std::string& source, double step_s);
// What a study without a model (SUMO drives everyone) reports in the controller's place.
nlohmann::json no_controller_metrics();

struct StudyResult {
  std::vector<VehicleTrace> traces;
  std::string vehicles_csv;  // one row per vehicle: trip, fuel, CO2 (measure/emissions.h)
  std::vector<CollisionEvent> collisions;
  nlohmann::json metrics;
  std::size_t steps = 0;
  double wall_s = 0.0;     // simulation loop only (scenario building excluded)
};

struct PlatoonOptions {
  StudyCommon common;
  int followers = 10;
  LeaderProfile profile;
  // Initial bumper-to-bumper gap of every follower; <= 0: the reference file's gaps where it has
  // them, else for a follower a model drives its equilibrium gap at the leader's initial speed
  // (a = 0 at r = 0 with a steady history, within the envelope's spacings), else (SUMO's drivers,
  // or a model without an equilibrium there, with a warning) 2 m + 1.5 s x the leader's initial
  // speed (a typical ACC setting). metrics["start"] says which.
  double initial_gap_m = 0.0;
  // For the first warmup_s the followers are scripted (the reference followers' real speeds, or
  // constant speed) while their history buffers fill; then the model takes over.
  double warmup_s = 5.0;
  // A heterogeneous platoon: follower i is driven by follower_models[i] (each with the envelope of
  // its own file), e.g. each real car of a replayed run by the model trained on its own link. Must
  // then hold exactly `followers` entries, and run_platoon's model is ignored.
  struct FollowerModel {
    const CarFollowingModel* model = nullptr;
    Envelope envelope;
    std::string source;  // for metrics.json
  };
  std::vector<FollowerModel> follower_models;
};
// With a reference platoon (a replayed file), metrics.json's "replay" holds per follower the speed
// and spacing RMSE against the measured follower after the warm-up, and the measured and simulated
// amplification of its link (speed std over its leader's, over the same rows).
StudyResult run_platoon(const CarFollowingModel* model, const PlatoonOptions& options);

struct RingOptions {
  StudyCommon common;
  RingSpec ring;
  int vehicles = 22;
  double duration_s = 300.0;
  double initial_speed = 5.0;
  // Vehicle 0 brakes at perturb_decel for perturb_s starting at perturb_at_s (scripted), the small
  // disturbance from which a string-unstable model grows a stop-and-go wave.
  double perturb_at_s = 20.0, perturb_s = 2.0, perturb_decel = 2.0;
  double warmup_s = 1.0;  // everyone scripted at initial_speed first (fills the history)
  // A fleet of car makes (sweep --fleet; study/road_drivers.h): each driven vehicle (with mixed
  // traffic, each equipped one) is driven by one make's model (make_draw) instead of `model`
  // (then nullptr).
  std::vector<FleetEntry> fleet;
};
StudyResult run_ring(const CarFollowingModel* model, const RingOptions& options);

struct BottleneckOptions {
  StudyCommon common;
  BottleneckSpec road;
  double controlled_share = 1.0;  // fraction of inserted vehicles the model drives (every k-th)
  double warmup_s = 60.0;         // the detector counts after this
  // At perturb_at_s (< 0: at warmup_s) the vehicle nearest to the middle of the neck brakes at
  // perturb_decel for perturb_s (scripted), the disturbance whose growth along its followers is the
  // bottleneck's string-stability measure (measure/run_metrics.h). perturb_decel 0: none.
  double perturb_at_s = -1.0, perturb_s = 1.0, perturb_decel = 1.0;
  // A fleet of car makes, as RingOptions::fleet.
  std::vector<FleetEntry> fleet;
};
StudyResult run_bottleneck(const CarFollowingModel* model, const BottleneckOptions& options);

// The on-ramp motorway (sim/scenario.h, build_onramp), run like any user scenario through
// study/scenario_run.h: the flows' vType is `common.type` (or, in mixed traffic, the human vType),
// and the model drives a share of the departing vehicles (controlled_share, or the mixed share
// drawn per vehicle id from the seed), switched to a copy of that type. Without a model in mixed
// traffic the equipped share is switched to SUMO's ACC. Traces: the model-driven vehicles.
struct OnRampOptions {
  StudyCommon common;
  OnRampSpec road;
  double controlled_share = 1.0;  // without mixed traffic
  double warmup_s = 120.0;        // the traffic statistics count from here
  // A fleet of car makes (sweep --fleet; study/fleet_catalog.h): with mixed traffic, the equipped
  // share becomes these penetration targets, each vehicle one make (make_draw), instead of `model`.
  std::vector<FleetEntry> fleet;
};
StudyResult run_onramp(const CarFollowingModel* model, const OnRampOptions& options);

}  // namespace racer::sumo
