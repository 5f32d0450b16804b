#pragma once
// The three road layouts, generated at run time from plain SUMO sources (.nod.xml/.edg.xml, then
// netconvert) so their size follows the study (road length from the leader profile, ring
// circumference from the user). Every file is written into one folder the caller keeps or deletes;
// scenarios/ in the repository holds the same sources for the default sizes, for sumo-gui.
#include <filesystem>
#include <string>
#include <vector>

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
};

struct VehiclePlacement {
  std::string id;
  int route_edge = 0;       // index into the route's edges where it departs
  double depart_pos_m = 0;  // on that edge
  double depart_speed = 0;
};

struct Scenario {
  std::filesystem::path dir, net_file, route_file, additional_file;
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

// Fixed-position vehicles (platoon, ring) are listed in the route file with insertion checks off,
// so SUMO places them exactly where asked at t = 0 (they appear after the first step).
Scenario build_straight(const std::filesystem::path& dir, const StraightSpec& spec, const VehicleTypeSpec& type,
                        const std::vector<VehiclePlacement>& vehicles, const std::string& netconvert = "netconvert");
Scenario build_ring(const std::filesystem::path& dir, const RingSpec& spec, const VehicleTypeSpec& type,
                    const std::vector<VehiclePlacement>& vehicles, const std::string& netconvert = "netconvert");
// Vehicles enter as a flow at the start of the road (ids "flow.0", "flow.1", ...).
Scenario build_bottleneck(const std::filesystem::path& dir, const BottleneckSpec& spec, const VehicleTypeSpec& type,
                          const std::string& netconvert = "netconvert");

// Lengths of the given edges' first lanes as netconvert built them (read from the .net.xml).
std::vector<double> edge_lengths(const std::filesystem::path& net_file, const std::vector<std::string>& edges);

}  // namespace racer::sumo
