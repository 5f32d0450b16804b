#include "calibrate/sumo_vtype.h"

#include <algorithm>
#include <cstdio>
#include <sstream>
#include <stdexcept>

#include <pugixml.hpp>

namespace racer {
namespace {

std::string num(double x) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.6g", x);
  return buf;
}

// A passenger car's length (SUMO's default), written explicitly since the ACC export depends on it.
constexpr double kExportLength = 5.0;

void attr(pugi::xml_node& n, const char* name, double x) { n.append_attribute(name).set_value(num(x).c_str()); }

}  // namespace

bool has_sumo_vtype(const std::string& kind) { return kind == "acc" || kind == "idm"; }

std::string sumo_vtype_xml(const std::string& kind, const nlohmann::json& p, const std::string& id) {
  pugi::xml_document doc;
  pugi::xml_node vt = doc.append_child("vType");
  vt.append_attribute("id").set_value(id.c_str());
  if (kind == "acc") {
    vt.append_attribute("carFollowModel").set_value("ACC");
    attr(vt, "tau", p.at("T").get<double>());
    // Measured on SUMO 1.15 (scripts/acc_vtype_check.sh): its ACC holds minGap + tau v + the
    // follower's own length (+ up to 2 m below 15 m/s), so the length is written and taken off.
    attr(vt, "length", kExportLength);
    attr(vt, "minGap", std::max(0.0, p.at("s0").get<double>() - kExportLength));
    attr(vt, "accel", p.at("a_max").get<double>());
    attr(vt, "decel", p.at("b_max").get<double>());
    attr(vt, "emergencyDecel", std::max(9.0, p.at("b_max").get<double>()));
    attr(vt, "maxSpeed", p.at("v_set").get<double>());
    attr(vt, "speedControlGain", -p.at("k_set").get<double>());
    const double k_s = p.at("k_s").get<double>(), k_v = p.at("k_v").get<double>();
    attr(vt, "gapControlGainSpace", k_s);
    attr(vt, "gapControlGainSpeed", k_v);
    attr(vt, "gapClosingControlGainSpace", k_s);
    attr(vt, "gapClosingControlGainSpeed", k_v);
    attr(vt, "collisionAvoidanceGainSpace", k_s + p.at("k_ca_s").get<double>());
    attr(vt, "collisionAvoidanceGainSpeed", k_v + p.at("k_ca_v").get<double>());
  } else if (kind == "idm") {
    vt.append_attribute("carFollowModel").set_value("IDM");
    attr(vt, "tau", p.at("T").get<double>());
    attr(vt, "minGap", p.at("s0").get<double>());
    attr(vt, "accel", p.at("a").get<double>());
    attr(vt, "decel", p.at("b").get<double>());
    attr(vt, "maxSpeed", p.at("v0").get<double>());
    attr(vt, "delta", p.at("delta").get<double>());
  } else {
    throw std::invalid_argument("no SUMO vType for model kind '" + kind + "' (acc and idm have one)");
  }
  // A calibrated car drives as calibrated: no driver imperfection, its own speed.
  vt.append_attribute("sigma").set_value("0");
  vt.append_attribute("speedFactor").set_value("1");
  std::ostringstream out;
  doc.save(out, "    ", pugi::format_raw | pugi::format_no_declaration);
  return out.str();
}

std::string sumo_additional_xml(const std::string& vtypes_xml, const std::string& comment) {
  std::string c = comment;
  for (std::size_t i = c.find("--"); i != std::string::npos; i = c.find("--")) c.replace(i, 2, "- -");  // XML comments
  return "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<!-- " + c + " -->\n<additional>\n" + vtypes_xml + "</additional>\n";
}

}  // namespace racer
