#pragma once
// The four road layouts, generated at run time from plain SUMO sources (.nod.xml/.edg.xml, then
// netconvert) so their size follows the study (road length from the leader profile, ring
// circumference from the user). Every file is written into one folder the caller keeps or deletes;
// scenarios/ in the repository holds the same sources for the default sizes, for sumo-gui. All of
// it is built with pugixml (sim/xml.h), so ids and paths with '&', '<', '"' or spaces stay valid.
#include <filesystem>
#include <string>
#include <vector>

#include <pugixml.hpp>

namespace racer::sumo {

// One vType for every vehicle. Controlled vehicles ignore its car-following model while racer
// commands them; the model matters for uncontrolled vehicles and after a safety fallback.
struct VehicleTypeSpec {
  std::string id = "car";
  double length_m = 5.0;
  double min_gap_m = 2.5;
  double accel = 2.6;
  double decel = 4.5;
  double emergency_decel = 9.0;
  double max_speed = 50.0;
  std::string car_follow_model = "ACC";  // SUMO's built-in ACC; "Krauss", "IDM", ...
  double sigma = 0.0;  // driver imperfection; 0: no random dawdling, so SUMO-driven runs are deterministic
  // The spread of the speedFactor SUMO draws per vehicle. 0: none, so every equipped car's set speed
  // is the lane's limit; < 0: SUMO's default (0.1; the human drivers of a mixed study).
  double speed_dev = 0.0;
  // SUMO's default for passenger cars, written out so fuel and CO2 never depend on a SUMO default
  // changing: a Euro 4 gasoline car of the HBEFA 3.1 model.
  std::string emission_class = "HBEFA3/PC_G_EU4";
};

// Appends <vType .../> for `t` to `parent` (a <routes> or <additional> element).
void append_vtype(pugi::xml_node parent, const VehicleTypeSpec& t);

struct VehiclePlacement {
  std::string id;
  int route_edge = 0;       // index into the route's edges where it departs
  double depart_pos_m = 0;  // on that edge
  double depart_speed = 0;
};

struct Scenario {
  std::filesystem::path dir, net_file, route_file, additional_file;
  std::filesystem::path config_file;  // road.sumocfg where the scenario is run as a SUMO configuration (on-ramp)
  std::vector<std::string> edges;  // route order
  double route_length_m = 0.0;     // one lap on the ring
  bool ring = false;
  std::vector<std::string> detectors;
};

struct StraightSpec {
  double length_m = 10000.0;
  double speed_limit = 40.0;
  double detector_pos_m = 500.0;
};

struct RingSpec {
  // Sugiyama et al. 2008 drove 22 cars on 230 m (human drivers at ~0.7 s time gaps, 8 m/s). ACC
  // followers keep longer gaps: on 400 m the uniform flow of models trained on the built-in data
  // (about 1.2 s) runs at 9-10 m/s, inside their training envelope (4.7-32 m/s), where on 260 m it
  // would be 3.4 m/s, below it (and SUMO's own ACC stands still there, docs/results.md).
  double circumference_m = 400.0;
  double speed_limit = 30.0;
  int arc_points = 12;  // shape points per quarter circle
  // Laps in the route (its repeat count). SUMO builds the repeated route edge by edge when it loads
  // it, in time quadratic in its length (a long ring's load time dominates a short run: time it with
  // `racer-sumo ring --duration 1`), so studies size it to the run.
  int laps = 100000;
};

struct BottleneckSpec {
  double length_m = 4000.0;
  double neck_start_m = 2000.0;
  double neck_end_m = 2500.0;
  double speed_limit = 30.0;
  double neck_speed_limit = 12.0;
  double detector_pos_m = 100.0;  // on the edge after the neck (measures discharge flow)
  double vehicles_per_hour = 1800.0;
  double depart_speed = 20.0;
  double duration_s = 600.0;
};

// A motorway with an on-ramp: `lanes` lanes; the ramp joins as an extra rightmost lane (the
// acceleration lane) of the `merge` edge, which has no connection onwards, so ramp vehicles must
// change lanes (SUMO's LC2013) before it ends. Edges: main_up, ramp -> merge -> main_down.
// Flows "main" and "ramp" of vType `type` (the human drivers of a penetration study) from 0 to
// duration_s; induction loops on every lane of main_down. Also writes road.sumocfg (step length,
// end), so the road runs like any user scenario (study/scenario_run.h).
struct OnRampSpec {
  int lanes = 2;
  double upstream_m = 1500.0;   // main_up
  double merge_m = 250.0;       // the acceleration lane
  double downstream_m = 1500.0; // main_down
  double ramp_m = 400.0;
  double speed_limit = 30.0;
  double ramp_speed_limit = 22.0;
  double main_vehicles_per_hour = 3000.0;  // over all lanes
  double ramp_vehicles_per_hour = 600.0;
  double depart_speed_fraction = 0.8;      // departSpeed = fraction x the edge's limit
  double duration_s = 600.0;
  double step_length_s = 0.1;
  double detector_pos_m = 300.0;  // on main_down
  // > 0: the motorway (main_up and main_down) starts filled at this density per lane, evenly
  // spaced at depart_speed_fraction x the limit (vehicles "pre.<lane>.<k>"), so a study or a
  // benchmark starts with traffic on the road instead of waiting for the flows to fill it.
  double initial_density_veh_per_km = 0.0;
};

// Fixed-position vehicles (platoon, ring) are listed in the route file with insertion checks off,
// so SUMO places them exactly where asked at t = 0 (they appear after the first step).
Scenario build_straight(const std::filesystem::path& dir, const StraightSpec& spec, const VehicleTypeSpec& type,
                        const std::vector<VehiclePlacement>& vehicles, const std::string& netconvert = "netconvert");
Scenario build_ring(const std::filesystem::path& dir, const RingSpec& spec, const VehicleTypeSpec& type,
                    const std::vector<VehiclePlacement>& vehicles, const std::string& netconvert = "netconvert");
// Vehicles enter as a flow at the start of the road (ids "flow.0", "flow.1", ...).
Scenario build_bottleneck(const std::filesystem::path& dir, const BottleneckSpec& spec, const VehicleTypeSpec& type,
                          const std::string& netconvert = "netconvert");
Scenario build_onramp(const std::filesystem::path& dir, const OnRampSpec& spec, const VehicleTypeSpec& type,
                      const std::string& netconvert = "netconvert");

// Lengths of the given edges' first lanes as netconvert built them (read from the .net.xml).
std::vector<double> edge_lengths(const std::filesystem::path& net_file, const std::vector<std::string>& edges);

}  // namespace racer::sumo
