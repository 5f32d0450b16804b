#include "sim/scenario.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numbers>

#include "common/atomic_file.h"
#include "common/error.h"
#include "sim/process.h"
#include "sim/xml.h"

namespace racer::sumo {
namespace {

// The SUMO sources of one road: nodes, edges, optional explicit connections.
struct RoadSources {
  pugi::xml_document nodes, edges, connections;
  pugi::xml_node node_root, edge_root, connection_root;
  RoadSources() {
    node_root = nodes.append_child("nodes");
    edge_root = edges.append_child("edges");
    connection_root = connections.append_child("connections");
  }
  void node(const std::string& id, double x, double y) {
    auto n = node_root.append_child("node");
    set_attr(n, "id", id);
    set_attr(n, "x", x);
    set_attr(n, "y", y);
  }
  pugi::xml_node edge(const std::string& id, const std::string& from, const std::string& to, int lanes, double speed) {
    auto e = edge_root.append_child("edge");
    set_attr(e, "id", id);
    set_attr(e, "from", from);
    set_attr(e, "to", to);
    set_attr(e, "numLanes", std::to_string(lanes));
    set_attr(e, "speed", speed);
    return e;
  }
  void connection(const std::string& from, int from_lane, const std::string& to, int to_lane) {
    auto c = connection_root.append_child("connection");
    set_attr(c, "from", from);
    set_attr(c, "to", to);
    set_attr(c, "fromLane", std::to_string(from_lane));
    set_attr(c, "toLane", std::to_string(to_lane));
  }
};

void netconvert_net(const Scenario& sc, const RoadSources& road, const std::string& netconvert) {
  save_xml(road.nodes, sc.dir / "road.nod.xml");
  save_xml(road.edges, sc.dir / "road.edg.xml");
  std::vector<std::string> argv{netconvert, "-n", (sc.dir / "road.nod.xml").string(), "-e", (sc.dir / "road.edg.xml").string()};
  if (road.connection_root.first_child()) {
    save_xml(road.connections, sc.dir / "road.con.xml");
    argv.insert(argv.end(), {"-x", (sc.dir / "road.con.xml").string()});
  }
  argv.insert(argv.end(), {"-o", sc.net_file.string(), "--no-internal-links", "true", "--no-turnarounds", "true",
                           "--offset.disable-normalization", "true", "--no-warnings", "true"});
  run_tool(argv, sc.dir / "netconvert.log", std::chrono::seconds(30), "netconvert (SUMO's network builder)");
}

Scenario prepare(const std::filesystem::path& dir) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw InputError(dir.string(), 0, "", "cannot create the scenario folder: " + ec.message());
  Scenario sc;
  sc.dir = dir;
  sc.net_file = dir / "road.net.xml";
  sc.route_file = dir / "road.rou.xml";
  sc.additional_file = dir / "road.add.xml";
  return sc;
}

double total(const std::vector<double>& xs) {
  double s = 0.0;
  for (double x : xs) s += x;
  return s;
}

void check_positions(const Scenario& sc, const std::vector<VehiclePlacement>& vehicles) {
  const auto lengths = edge_lengths(sc.net_file, sc.edges);
  for (const auto& v : vehicles) {
    if (v.route_edge < 0 || v.route_edge >= static_cast<int>(lengths.size()) || v.depart_pos_m < 0.0 ||
        v.depart_pos_m > lengths[static_cast<std::size_t>(v.route_edge)]) {
      throw InputError("vehicle '" + v.id + "' would start outside the road (edge " + std::to_string(v.route_edge) +
                       ", position " + xml_number(v.depart_pos_m) + " m); make the road longer or the platoon shorter");
    }
  }
}

// <routes> with the vType and one route.
pugi::xml_node routes_with_type(pugi::xml_document& doc, const VehicleTypeSpec& type, const std::string& route_edges,
                                const char* route_id = "r") {
  auto routes = doc.append_child("routes");
  append_vtype(routes, type);
  auto r = routes.append_child("route");
  set_attr(r, "id", route_id);
  set_attr(r, "edges", route_edges);
  return routes;
}

void append_vehicles(pugi::xml_node routes, const VehicleTypeSpec& t, const std::vector<VehiclePlacement>& vehicles) {
  for (const auto& v : vehicles) {
    auto e = routes.append_child("vehicle");
    set_attr(e, "id", v.id);
    set_attr(e, "type", t.id);
    set_attr(e, "route", "r");
    set_attr(e, "depart", "0");
    set_attr(e, "departEdge", std::to_string(v.route_edge));
    set_attr(e, "departPos", v.depart_pos_m);
    set_attr(e, "departSpeed", v.depart_speed);
    set_attr(e, "insertionChecks", "none");
  }
}

// <additional> with one induction loop per lane, all writing to `dir`/detector.xml.
void write_detectors(const Scenario& sc, const std::vector<std::pair<std::string, double>>& loops) {
  pugi::xml_document doc;
  auto add = doc.append_child("additional");
  for (const auto& [lane, pos] : loops) {
    auto d = add.append_child("inductionLoop");
    set_attr(d, "id", loops.size() == 1 ? std::string("detector") : "detector_" + lane);
    set_attr(d, "lane", lane);
    set_attr(d, "pos", pos);
    set_attr(d, "period", "3600");
    set_attr(d, "file", (sc.dir / "detector.xml").string());
  }
  save_xml(doc, sc.additional_file);
}

}  // namespace

void append_vtype(pugi::xml_node parent, const VehicleTypeSpec& t) {
  auto v = parent.append_child("vType");
  set_attr(v, "id", t.id);
  set_attr(v, "length", t.length_m);
  set_attr(v, "minGap", t.min_gap_m);
  set_attr(v, "accel", t.accel);
  set_attr(v, "decel", t.decel);
  set_attr(v, "emergencyDecel", t.emergency_decel);
  set_attr(v, "maxSpeed", t.max_speed);
  set_attr(v, "sigma", t.sigma);
  set_attr(v, "speedFactor", "1");
  if (t.speed_dev >= 0.0) set_attr(v, "speedDev", t.speed_dev);
  set_attr(v, "carFollowModel", t.car_follow_model);
  set_attr(v, "emissionClass", t.emission_class);
}

std::vector<double> edge_lengths(const std::filesystem::path& net_file, const std::vector<std::string>& edges) {
  pugi::xml_document doc;
  load_xml(doc, net_file, "the SUMO network");
  std::vector<double> out;
  for (const auto& id : edges) {
    const auto edge = doc.child("net").find_child_by_attribute("edge", "id", id.c_str());
    const auto lane = edge.child("lane");
    if (!lane) throw InputError(net_file.string(), 0, id, "edge missing from the network");
    out.push_back(lane.attribute("length").as_double());
  }
  return out;
}

Scenario build_straight(const std::filesystem::path& dir, const StraightSpec& spec, const VehicleTypeSpec& type,
                        const std::vector<VehiclePlacement>& vehicles, const std::string& netconvert) {
  if (!(spec.length_m > 10.0)) throw InputError("the straight road must be longer than 10 m");
  Scenario sc = prepare(dir);
  sc.edges = {"road"};
  RoadSources road;
  road.node("start", 0.0, 0.0);
  road.node("end", spec.length_m, 0.0);
  set_attr(road.edge("road", "start", "end", 1, spec.speed_limit), "spreadType", "center");
  netconvert_net(sc, road, netconvert);
  sc.route_length_m = total(edge_lengths(sc.net_file, sc.edges));
  check_positions(sc, vehicles);
  pugi::xml_document routes;
  append_vehicles(routes_with_type(routes, type, "road"), type, vehicles);
  save_xml(routes, sc.route_file);
  write_detectors(sc, {{"road_0", std::min(spec.detector_pos_m, sc.route_length_m - 1.0)}});
  sc.detectors = {"detector"};
  return sc;
}

Scenario build_ring(const std::filesystem::path& dir, const RingSpec& spec, const VehicleTypeSpec& type,
                    const std::vector<VehiclePlacement>& vehicles, const std::string& netconvert) {
  if (!(spec.circumference_m >= 40.0)) throw InputError("the ring circumference must be at least 40 m");
  Scenario sc = prepare(dir);
  sc.ring = true;
  const double radius = spec.circumference_m / (2.0 * std::numbers::pi);
  RoadSources road;
  for (int q = 0; q < 4; ++q) {
    const double a = q * std::numbers::pi / 2.0;
    road.node("n" + std::to_string(q), radius * std::cos(a), radius * std::sin(a));
  }
  for (int q = 0; q < 4; ++q) {
    const double a = q * std::numbers::pi / 2.0;
    std::string shape;
    for (int k = 0; k <= spec.arc_points; ++k) {
      const double b = a + (std::numbers::pi / 2.0) * k / spec.arc_points;
      shape += (k ? " " : "") + xml_number(radius * std::cos(b)) + "," + xml_number(radius * std::sin(b));
    }
    const std::string id = "q" + std::to_string(q);
    sc.edges.push_back(id);
    // spreadType center puts the lane on the drawn circle, so the lane lengths add up to the
    // circumference instead of a circle offset by half a lane width.
    auto e = road.edge(id, "n" + std::to_string(q), "n" + std::to_string((q + 1) % 4), 1, spec.speed_limit);
    set_attr(e, "spreadType", "center");
    set_attr(e, "shape", shape);
  }
  netconvert_net(sc, road, netconvert);
  sc.route_length_m = total(edge_lengths(sc.net_file, sc.edges));
  check_positions(sc, vehicles);
  pugi::xml_document routes;
  auto root = routes_with_type(routes, type, "q0 q1 q2 q3");
  // repeat keeps every vehicle circulating for the whole run (a lap per repetition).
  set_attr(root.child("route"), "repeat", std::to_string(std::max(1, spec.laps)));
  append_vehicles(root, type, vehicles);
  save_xml(routes, sc.route_file);
  write_detectors(sc, {{"q0_0", 1.0}});
  sc.detectors = {"detector"};
  return sc;
}

Scenario build_bottleneck(const std::filesystem::path& dir, const BottleneckSpec& spec, const VehicleTypeSpec& type,
                          const std::string& netconvert) {
  if (!(0.0 < spec.neck_start_m && spec.neck_start_m < spec.neck_end_m && spec.neck_end_m < spec.length_m)) {
    throw InputError("the bottleneck needs 0 < neck start < neck end < road length");
  }
  if (!(spec.neck_speed_limit > 0.0 && spec.vehicles_per_hour > 0.0)) {
    throw InputError("the bottleneck speed limit and the demand (vehicles per hour) must be > 0");
  }
  Scenario sc = prepare(dir);
  sc.edges = {"upstream", "neck", "downstream"};
  RoadSources road;
  road.node("a", 0.0, 0.0);
  road.node("b", spec.neck_start_m, 0.0);
  road.node("c", spec.neck_end_m, 0.0);
  road.node("d", spec.length_m, 0.0);
  road.edge("upstream", "a", "b", 1, spec.speed_limit);
  road.edge("neck", "b", "c", 1, spec.neck_speed_limit);
  road.edge("downstream", "c", "d", 1, spec.speed_limit);
  netconvert_net(sc, road, netconvert);
  const auto lengths = edge_lengths(sc.net_file, sc.edges);
  sc.route_length_m = total(lengths);
  pugi::xml_document routes;
  auto root = routes_with_type(routes, type, "upstream neck downstream");
  auto flow = root.append_child("flow");
  set_attr(flow, "id", "flow");
  set_attr(flow, "type", type.id);
  set_attr(flow, "route", "r");
  set_attr(flow, "begin", "0");
  set_attr(flow, "end", spec.duration_s);
  set_attr(flow, "vehsPerHour", spec.vehicles_per_hour);
  set_attr(flow, "departSpeed", spec.depart_speed);
  set_attr(flow, "departPos", "base");
  save_xml(routes, sc.route_file);
  write_detectors(sc, {{"downstream_0", std::min(spec.detector_pos_m, lengths[2] - 1.0)}});
  sc.detectors = {"detector"};
  return sc;
}

Scenario build_onramp(const std::filesystem::path& dir, const OnRampSpec& spec, const VehicleTypeSpec& type,
                      const std::string& netconvert) {
  if (spec.lanes < 1 || spec.lanes > 6) throw InputError("the on-ramp motorway needs 1 to 6 lanes");
  if (!(spec.upstream_m > 50.0 && spec.merge_m > 20.0 && spec.downstream_m > 50.0 && spec.ramp_m > 20.0)) {
    throw InputError("the on-ramp road's sections must be longer than 50 m (the merge and the ramp than 20 m)");
  }
  if (!(spec.speed_limit > 0.0 && spec.ramp_speed_limit > 0.0 && spec.main_vehicles_per_hour > 0.0 &&
        spec.ramp_vehicles_per_hour >= 0.0 && spec.duration_s > 0.0 && spec.step_length_s > 0.0)) {
    throw InputError("the on-ramp road's speed limits, main demand, duration and step must be > 0 (ramp demand >= 0)");
  }
  Scenario sc = prepare(dir);
  sc.config_file = dir / "road.sumocfg";
  sc.edges = {"main_up", "merge", "main_down"};
  const double b = spec.upstream_m, c = b + spec.merge_m, d = c + spec.downstream_m;
  RoadSources road;
  road.node("a", 0.0, 0.0);
  road.node("b", b, 0.0);
  road.node("c", c, 0.0);
  road.node("d", d, 0.0);
  // The ramp comes in from the right at a shallow angle.
  road.node("r", b - spec.ramp_m * std::cos(0.15), -spec.ramp_m * std::sin(0.15));
  road.edge("main_up", "a", "b", spec.lanes, spec.speed_limit);
  road.edge("ramp", "r", "b", 1, spec.ramp_speed_limit);
  road.edge("merge", "b", "c", spec.lanes + 1, spec.speed_limit);
  road.edge("main_down", "c", "d", spec.lanes, spec.speed_limit);
  // Lane 0 of the merge edge is the acceleration lane: reached from the ramp, leading nowhere.
  road.connection("ramp", 0, "merge", 0);
  for (int l = 0; l < spec.lanes; ++l) {
    road.connection("main_up", l, "merge", l + 1);
    road.connection("merge", l + 1, "main_down", l);
  }
  netconvert_net(sc, road, netconvert);
  sc.route_length_m = total(edge_lengths(sc.net_file, sc.edges));

  pugi::xml_document routes;
  auto root = routes.append_child("routes");
  append_vtype(root, type);
  auto route = [&](const char* id, const char* edges) {
    auto r = root.append_child("route");
    set_attr(r, "id", id);
    set_attr(r, "edges", edges);
  };
  route("main", "main_up merge main_down");
  route("ramp", "ramp merge main_down");
  auto flow = [&](const char* id, const char* route_id, double per_hour, double speed, const char* lane) {
    if (per_hour <= 0.0) return;
    auto f = root.append_child("flow");
    set_attr(f, "id", id);
    set_attr(f, "type", type.id);
    set_attr(f, "route", route_id);
    set_attr(f, "begin", "0");
    set_attr(f, "end", spec.duration_s);
    set_attr(f, "vehsPerHour", per_hour);
    set_attr(f, "departSpeed", speed);
    set_attr(f, "departLane", lane);
    set_attr(f, "departPos", "base");
  };
  if (spec.initial_density_veh_per_km > 0.0) {
    // Placed vehicles first (SUMO wants its route file sorted by departure), all departing at 0.
    const double gap = 1000.0 / spec.initial_density_veh_per_km;
    if (gap <= type.length_m + type.min_gap_m) throw InputError("the on-ramp road's initial density leaves no room between vehicles");
    const auto lengths = edge_lengths(sc.net_file, {"main_up", "main_down"});
    auto r = root.append_child("route");
    set_attr(r, "id", "main_down_only");
    set_attr(r, "edges", "main_down");
    for (int e = 0; e < 2; ++e) {
      for (int l = 0; l < spec.lanes; ++l) {
        // Lanes staggered by half a gap, so neighbours do not drive side by side.
        for (double x = lengths[e] - 1.0 - 0.5 * gap * (l % 2); x > type.length_m; x -= gap) {
          auto v = root.append_child("vehicle");
          set_attr(v, "id", std::string("pre.") + (e ? "down." : "up.") + std::to_string(l) + "." + std::to_string(static_cast<long>(x)));
          set_attr(v, "type", type.id);
          set_attr(v, "route", e ? "main_down_only" : "main");
          set_attr(v, "depart", "0");
          set_attr(v, "departLane", std::to_string(l));
          set_attr(v, "departPos", x);
          set_attr(v, "departSpeed", spec.depart_speed_fraction * spec.speed_limit);
        }
      }
    }
  }
  flow("main", "main", spec.main_vehicles_per_hour, spec.depart_speed_fraction * spec.speed_limit, "best");
  flow("ramp", "ramp", spec.ramp_vehicles_per_hour, spec.depart_speed_fraction * spec.ramp_speed_limit, "0");
  save_xml(routes, sc.route_file);

  const double det = std::min(spec.detector_pos_m, edge_lengths(sc.net_file, {"main_down"}).front() - 1.0);
  std::vector<std::pair<std::string, double>> loops;
  for (int l = 0; l < spec.lanes; ++l) {
    loops.push_back({"main_down_" + std::to_string(l), det});
    sc.detectors.push_back("detector_main_down_" + std::to_string(l));
  }
  write_detectors(sc, loops);
  if (loops.size() == 1) sc.detectors = {"detector"};

  pugi::xml_document cfg;
  auto conf = cfg.append_child("configuration");
  auto input = conf.append_child("input");
  set_attr(input.append_child("net-file"), "value", sc.net_file.filename().string());
  set_attr(input.append_child("route-files"), "value", sc.route_file.filename().string());
  set_attr(input.append_child("additional-files"), "value", sc.additional_file.filename().string());
  auto time = conf.append_child("time");
  set_attr(time.append_child("begin"), "value", "0");
  set_attr(time.append_child("end"), "value", spec.duration_s);
  set_attr(time.append_child("step-length"), "value", spec.step_length_s);
  save_xml(cfg, sc.config_file);
  return sc;
}

}  // namespace racer::sumo
