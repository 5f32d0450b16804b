#include "sim/scenario.h"

#include <chrono>
#include <cmath>
#include <numbers>
#include <sstream>

#include <pugixml.hpp>

#include "common/atomic_file.h"
#include "common/error.h"
#include "sim/process.h"

namespace racer::sumo {
namespace {

std::string num(double x) {
  std::ostringstream os;
  os.precision(10);
  os << x;
  return os.str();
}

void write(const std::filesystem::path& path, const std::string& text) {
  write_file_atomically(path, text, Overwrite::kYes);
}

std::string vtype_xml(const VehicleTypeSpec& t) {
  // sigma 0 and speedDev 0: no random dawdling and no random speed factor (SUMO's default speedDev
  // is 0.1), so SUMO-controlled runs are deterministic too and every equipped car's set speed is the
  // lane's limit.
  return "  <vType id=\"" + t.id + "\" length=\"" + num(t.length_m) + "\" minGap=\"" + num(t.min_gap_m) +
         "\" accel=\"" + num(t.accel) + "\" decel=\"" + num(t.decel) + "\" emergencyDecel=\"" +
         num(t.emergency_decel) + "\" maxSpeed=\"" + num(t.max_speed) + "\" sigma=\"0\" speedFactor=\"1\" speedDev=\"0\" carFollowModel=\"" +
         t.car_follow_model + "\"/>\n";
}

std::string vehicles_xml(const VehicleTypeSpec& t, const std::vector<VehiclePlacement>& vehicles) {
  std::string out;
  for (const auto& v : vehicles) {
    out += "  <vehicle id=\"" + v.id + "\" type=\"" + t.id + "\" route=\"r\" depart=\"0\" departEdge=\"" +
           std::to_string(v.route_edge) + "\" departPos=\"" + num(v.depart_pos_m) + "\" departSpeed=\"" +
           num(v.depart_speed) + "\" insertionChecks=\"none\"/>\n";
  }
  return out;
}

void netconvert_net(const Scenario& sc, const std::string& netconvert) {
  run_tool({netconvert, "-n", (sc.dir / "road.nod.xml").string(), "-e", (sc.dir / "road.edg.xml").string(), "-o",
            sc.net_file.string(), "--no-internal-links", "true", "--no-turnarounds", "true", "--offset.disable-normalization",
            "true", "--no-warnings", "true"},
           sc.dir / "netconvert.log", std::chrono::seconds(30), "netconvert (SUMO's network builder)");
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
                       ", position " + num(v.depart_pos_m) + " m); make the road longer or the platoon shorter");
    }
  }
}

}  // namespace

std::vector<double> edge_lengths(const std::filesystem::path& net_file, const std::vector<std::string>& edges) {
  pugi::xml_document doc;
  const auto result = doc.load_file(net_file.c_str());
  if (!result) throw InputError(net_file.string(), 0, "", std::string("not a readable SUMO network: ") + result.description());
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
  write(dir / "road.nod.xml", "<nodes>\n  <node id=\"start\" x=\"0\" y=\"0\"/>\n  <node id=\"end\" x=\"" + num(spec.length_m) +
                                  "\" y=\"0\"/>\n</nodes>\n");
  write(dir / "road.edg.xml", "<edges>\n  <edge id=\"road\" from=\"start\" to=\"end\" numLanes=\"1\" speed=\"" +
                                  num(spec.speed_limit) + "\" spreadType=\"center\"/>\n</edges>\n");
  netconvert_net(sc, netconvert);
  sc.route_length_m = total(edge_lengths(sc.net_file, sc.edges));
  check_positions(sc, vehicles);
  write(sc.route_file, "<routes>\n" + vtype_xml(type) + "  <route id=\"r\" edges=\"road\"/>\n" +
                           vehicles_xml(type, vehicles) + "</routes>\n");
  const double det = std::min(spec.detector_pos_m, sc.route_length_m - 1.0);
  write(sc.additional_file, "<additional>\n  <inductionLoop id=\"detector\" lane=\"road_0\" pos=\"" + num(det) +
                                "\" period=\"3600\" file=\"" + (dir / "detector.xml").string() + "\"/>\n</additional>\n");
  sc.detectors = {"detector"};
  return sc;
}

Scenario build_ring(const std::filesystem::path& dir, const RingSpec& spec, const VehicleTypeSpec& type,
                    const std::vector<VehiclePlacement>& vehicles, const std::string& netconvert) {
  if (!(spec.circumference_m >= 40.0)) throw InputError("the ring circumference must be at least 40 m");
  Scenario sc = prepare(dir);
  sc.ring = true;
  const double radius = spec.circumference_m / (2.0 * std::numbers::pi);
  std::string nodes = "<nodes>\n", edges = "<edges>\n";
  for (int q = 0; q < 4; ++q) {
    const double a = q * std::numbers::pi / 2.0;
    nodes += "  <node id=\"n" + std::to_string(q) + "\" x=\"" + num(radius * std::cos(a)) + "\" y=\"" +
             num(radius * std::sin(a)) + "\"/>\n";
    std::string shape;
    for (int k = 0; k <= spec.arc_points; ++k) {
      const double b = a + (std::numbers::pi / 2.0) * k / spec.arc_points;
      shape += (k ? " " : "") + num(radius * std::cos(b)) + "," + num(radius * std::sin(b));
    }
    const std::string id = "q" + std::to_string(q);
    sc.edges.push_back(id);
    // spreadType center puts the lane on the drawn circle, so the lane lengths add up to the
    // circumference instead of a circle offset by half a lane width.
    edges += "  <edge id=\"" + id + "\" from=\"n" + std::to_string(q) + "\" to=\"n" + std::to_string((q + 1) % 4) +
             "\" numLanes=\"1\" speed=\"" + num(spec.speed_limit) + "\" spreadType=\"center\" shape=\"" + shape +
             "\"/>\n";
  }
  write(dir / "road.nod.xml", nodes + "</nodes>\n");
  write(dir / "road.edg.xml", edges + "</edges>\n");
  netconvert_net(sc, netconvert);
  sc.route_length_m = total(edge_lengths(sc.net_file, sc.edges));
  check_positions(sc, vehicles);
  // repeat keeps every vehicle circulating for the whole run (a lap per repetition).
  write(sc.route_file, "<routes>\n" + vtype_xml(type) + "  <route id=\"r\" edges=\"q0 q1 q2 q3\" repeat=\"100000\"/>\n" +
                           vehicles_xml(type, vehicles) + "</routes>\n");
  write(sc.additional_file, "<additional>\n  <inductionLoop id=\"detector\" lane=\"q0_0\" pos=\"1\" period=\"3600\" file=\"" +
                                (dir / "detector.xml").string() + "\"/>\n</additional>\n");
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
  write(dir / "road.nod.xml", "<nodes>\n  <node id=\"a\" x=\"0\" y=\"0\"/>\n  <node id=\"b\" x=\"" + num(spec.neck_start_m) +
                                  "\" y=\"0\"/>\n  <node id=\"c\" x=\"" + num(spec.neck_end_m) + "\" y=\"0\"/>\n  <node id=\"d\" x=\"" +
                                  num(spec.length_m) + "\" y=\"0\"/>\n</nodes>\n");
  write(dir / "road.edg.xml", "<edges>\n  <edge id=\"upstream\" from=\"a\" to=\"b\" numLanes=\"1\" speed=\"" + num(spec.speed_limit) +
                                  "\"/>\n  <edge id=\"neck\" from=\"b\" to=\"c\" numLanes=\"1\" speed=\"" + num(spec.neck_speed_limit) +
                                  "\"/>\n  <edge id=\"downstream\" from=\"c\" to=\"d\" numLanes=\"1\" speed=\"" +
                                  num(spec.speed_limit) + "\"/>\n</edges>\n");
  netconvert_net(sc, netconvert);
  const auto lengths = edge_lengths(sc.net_file, sc.edges);
  sc.route_length_m = total(lengths);
  write(sc.route_file, "<routes>\n" + vtype_xml(type) + "  <route id=\"r\" edges=\"upstream neck downstream\"/>\n" +
                           "  <flow id=\"flow\" type=\"" + type.id + "\" route=\"r\" begin=\"0\" end=\"" + num(spec.duration_s) +
                           "\" vehsPerHour=\"" + num(spec.vehicles_per_hour) + "\" departSpeed=\"" + num(spec.depart_speed) +
                           "\" departPos=\"base\"/>\n</routes>\n");
  const double det = std::min(spec.detector_pos_m, lengths[2] - 1.0);
  write(sc.additional_file, "<additional>\n  <inductionLoop id=\"detector\" lane=\"downstream_0\" pos=\"" + num(det) +
                                "\" period=\"3600\" file=\"" + (dir / "detector.xml").string() + "\"/>\n</additional>\n");
  sc.detectors = {"detector"};
  return sc;
}

}  // namespace racer::sumo
