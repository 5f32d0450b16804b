#include "control/safety.h"

#include <sstream>

#include <pugixml.hpp>

#include "common/atomic_file.h"
#include "common/error.h"

namespace racer::sumo {

SafetyMode parse_safety(const std::string& name) {
  if (name == "off") return SafetyMode::kOff;
  if (name == "sumo") return SafetyMode::kSumo;
  throw InputError("unknown safety layer '" + name + "' (use off or sumo)");
}

std::string to_string(SafetyMode mode) { return mode == SafetyMode::kOff ? "off" : "sumo"; }

std::string guard_type_id(const VehicleTypeSpec& base) { return base.id + "_guard"; }

void check_guard(const SafetyOptions& safety, double step_s) {
  if (!(safety.headway_s >= step_s - 1e-9)) {
    throw InputError("the safety headway (" + std::to_string(safety.headway_s) +
                     " s) must be at least the simulation step (" + std::to_string(step_s) +
                     " s): SUMO's safe speed is collision-free only then");
  }
  if (!(safety.decel > 0.0) || !(safety.accel > 0.0)) throw InputError("the safety layer's decel and accel must be > 0");
}

namespace {

// What of a user's vType its guard keeps: everything that is not car-following.
bool guard_keeps(const std::string& attr) {
  static const char* kept[] = {"vClass", "emissionClass", "length", "minGap", "maxSpeed", "desiredMaxSpeed", "width",
                               "height", "color", "guiShape", "imgFile", "osgFile", "speedFactor", "speedDev", "mass",
                               "personCapacity", "containerCapacity", "boardingDuration", "loadingDuration",
                               "latAlignment", "minGapLat", "maxSpeedLat", "laneChangeModel"};
  for (const char* k : kept) {
    if (attr == k) return true;
  }
  return attr.rfind("lc", 0) == 0 || attr.rfind("jm", 0) == 0;
}

// What makes a vType the guard: SUMO's safe speed with the layer's reaction time and braking, no
// driver imperfection, and a decision at every step. SUMO applies its safe speed only at a
// vehicle's action steps: with a user's actionStepLength longer than the reaction time the bound
// is not collision-free (SUMO warns "may lead to collisions"; measured: a car of a vType with
// actionStepLength 1.0 behind a lead braking at 9 m/s^2 collided under the guard when it kept the
// user's 1.0). So the guard decides every step, as racer commands every step.
void set_guard_driving(pugi::xml_node type, const SafetyOptions& safety, double step_s) {
  type.append_attribute("actionStepLength") = step_s;
  type.append_attribute("carFollowModel") = "Krauss";
  type.append_attribute("sigma") = 0.0;
  type.append_attribute("tau") = safety.headway_s;
  type.append_attribute("accel") = safety.accel;
  type.append_attribute("decel") = safety.decel;
  type.append_attribute("emergencyDecel") = safety.decel;
}

}  // namespace

void append_guard_vtype(pugi::xml_node parent, const std::string& guard_id, pugi::xml_node user_vtype,
                        const SafetyOptions& safety, double step_s) {
  check_guard(safety, step_s);
  auto type = parent.append_child("vType");
  type.append_attribute("id") = guard_id.c_str();
  for (pugi::xml_attribute a : user_vtype.attributes()) {
    if (guard_keeps(a.name())) type.append_attribute(a.name()) = a.value();
  }
  set_guard_driving(type, safety, step_s);
  for (pugi::xml_node p : user_vtype.children("param")) type.append_copy(p);
}

std::filesystem::path write_guard_vtype(const std::filesystem::path& dir, const VehicleTypeSpec& base,
                                        const SafetyOptions& safety, double step_s) {
  check_guard(safety, step_s);
  pugi::xml_document doc;
  auto type = doc.append_child("additional").append_child("vType");
  type.append_attribute("id") = guard_type_id(base).c_str();
  type.append_attribute("length") = base.length_m;
  type.append_attribute("minGap") = base.min_gap_m;  // the same: getLeader's gap must not change with the type
  type.append_attribute("maxSpeed") = base.max_speed;
  type.append_attribute("speedFactor") = 1.0;
  type.append_attribute("speedDev") = 0.0;  // a type change must not draw a new speed factor
  set_guard_driving(type, safety, step_s);
  std::ostringstream os;
  doc.save(os, "  ");
  const auto path = dir / "guard_vtype.add.xml";
  std::filesystem::create_directories(dir);
  write_file_atomically(path, os.str(), Overwrite::kYes);
  return path;
}

}  // namespace racer::sumo
