#include "measure/emissions.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <limits>

#include "measure/metrics.h"

namespace racer::sumo {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::string upper(std::string s) {
  for (char& c : s) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  return s;
}

bool equipped_role(const std::string& role) { return role == "controlled" || role == "equipped"; }

}  // namespace

double fuel_density_g_per_l(const std::string& emission_class) {
  const std::string c = upper(emission_class);
  const auto slash = c.find('/');
  const std::string model = slash == std::string::npos ? "HBEFA" : c.substr(0, slash);
  const std::string name = slash == std::string::npos ? c : c.substr(slash + 1);
  if (model == "HBEFA") return 790.0;  // HBEFA 2.1 uses one density for every class
  const bool diesel = name.find("_D_") != std::string::npos || (name.size() > 2 && name.compare(name.size() - 2, 2, "_D") == 0) ||
                      name.rfind("HDV", 0) == 0 || name.rfind("BUS", 0) == 0 || name.rfind("COACH", 0) == 0;
  return diesel ? 836.0 : 742.0;
}

double VehicleFuel::fuel_l_per_100km() const { return distance_m >= 1.0 ? fuel_l / (distance_m / 100000.0) : kNaN; }
double VehicleFuel::co2_g_per_km() const { return distance_m >= 1.0 ? co2_g / (distance_m / 1000.0) : kNaN; }

std::vector<VehicleFuel> vehicle_fuel(const std::vector<TripRecord>& trips, const std::map<std::string, std::string>& classes,
                                      bool fuel_in_ml, const std::function<std::string(const std::string&)>& role_of,
                                      const std::map<std::string, std::string>& vehicle_classes) {
  std::vector<VehicleFuel> out;
  out.reserve(trips.size());
  for (const auto& t : trips) {
    VehicleFuel v;
    v.role = role_of(t.id);
    if (v.role.empty()) continue;
    v.id = t.id;
    v.vtype = t.vtype;
    if (const auto vc = vehicle_classes.find(t.vtype); vc != vehicle_classes.end()) v.vclass = vc->second;
    v.depart_s = t.depart_s;
    v.arrival_s = t.arrival_s;
    v.arrived = t.arrived;
    v.distance_m = t.route_length_m;
    v.travel_time_s = t.duration_s;
    v.time_loss_s = t.time_loss_s;
    v.waiting_time_s = t.waiting_time_s;
    v.stops = t.waiting_count;
    const auto cls = classes.find(t.vtype);
    const double density = fuel_density_g_per_l(cls == classes.end() ? "HBEFA3/PC_G_EU4" : cls->second);
    if (fuel_in_ml) {
      v.fuel_l = t.fuel / 1000.0;
      v.fuel_g = v.fuel_l * density;
    } else {
      v.fuel_g = t.fuel / 1000.0;
      v.fuel_l = v.fuel_g / density;
    }
    v.co2_g = t.co2_mg / 1000.0;
    out.push_back(std::move(v));
  }
  return out;
}

nlohmann::json fuel_json(const std::vector<VehicleFuel>& vehicles, const std::map<std::string, std::string>& classes) {
  struct Sum {
    std::size_t n = 0, arrived = 0;
    double dist = 0, fuel_l = 0, fuel_g = 0, co2 = 0, tt = 0, loss = 0;
    void add(const VehicleFuel& v) {
      ++n;
      dist += v.distance_m;
      fuel_l += v.fuel_l;
      fuel_g += v.fuel_g;
      co2 += v.co2_g;
      if (v.arrived) {
        ++arrived;
        tt += v.travel_time_s;
        loss += v.time_loss_s;
      }
    }
    nlohmann::json json() const {
      const double km = dist / 1000.0;
      return {{"vehicles", n},
              {"arrived", arrived},
              {"distance_km", km},
              {"fuel_l", fuel_l},
              {"fuel_g", fuel_g},
              {"fuel_l_per_100km", number_or_null(km > 1e-3 ? 100.0 * fuel_l / km : kNaN)},
              {"co2_kg", co2 / 1000.0},
              {"co2_g_per_km", number_or_null(km > 1e-3 ? co2 / km : kNaN)},
              {"mean_travel_time_s", number_or_null(arrived ? tt / static_cast<double>(arrived) : kNaN)},
              {"mean_time_loss_s", number_or_null(arrived ? loss / static_cast<double>(arrived) : kNaN)}};
    }
  };
  std::map<std::string, Sum> by_role;
  std::map<std::string, std::map<std::string, Sum>> by_role_class;  // role -> vClass
  bool classes_known = false;
  Sum all, equipped;
  std::map<std::string, double> density;
  for (const auto& v : vehicles) {
    by_role[v.role].add(v);
    all.add(v);
    if (!v.vclass.empty()) {
      classes_known = true;
      by_role_class[v.role][v.vclass].add(v);
      by_role_class["all"][v.vclass].add(v);
    }
    if (equipped_role(v.role)) equipped.add(v);
    const auto cls = classes.find(v.vtype);
    density[v.vtype] = fuel_density_g_per_l(cls == classes.end() ? "HBEFA3/PC_G_EU4" : cls->second);
  }
  nlohmann::json roles = nlohmann::json::object();
  for (const auto& [role, sum] : by_role) roles[role] = sum.json();
  roles["all"] = all.json();
  // Model-driven and SUMO-ACC vehicles together: what a penetration sweep compares with the humans.
  if (by_role.count("controlled") && by_role.count("equipped")) roles["equipped_any"] = equipped.json();
  nlohmann::json used_classes = nlohmann::json::object();
  for (const auto& [type, d] : density) {
    const auto cls = classes.find(type);
    used_classes[type] = cls == classes.end() ? "HBEFA3/PC_G_EU4 (assumed)" : cls->second;
  }
  nlohmann::json out{{"by_role", roles}, {"density_g_per_l", density}, {"emission_classes", used_classes},
                     {"source", "SUMO emissions device (tripinfo), fuel mass converted with the class's density"}};
  if (classes_known) {
    nlohmann::json rc = nlohmann::json::object();
    for (const auto& [role, per_class] : by_role_class) {
      for (const auto& [cls, sum] : per_class) rc[role][cls] = sum.json();
    }
    out["by_role_class"] = rc;
  }
  return out;
}

namespace {

double role_number(const nlohmann::json& fuel, const std::string& role, const char* key) {
  if (!fuel.is_object() || !fuel.contains("by_role")) return kNaN;
  const auto& roles = fuel.at("by_role");
  // "equipped" in a sweep means any vehicle not driven by a human: model-driven or SUMO's ACC.
  std::string r = role;
  if (role == "equipped") r = roles.contains("equipped_any") ? "equipped_any" : roles.contains("controlled") ? "controlled" : "equipped";
  if (!roles.contains(r) || !roles.at(r).contains(key) || !roles.at(r).at(key).is_number()) return kNaN;
  return roles.at(r).at(key).get<double>();
}

}  // namespace

double fleet_fuel_l_per_100km(const nlohmann::json& fuel, const std::string& role) {
  return role_number(fuel, role, "fuel_l_per_100km");
}
double fleet_co2_g_per_km(const nlohmann::json& fuel, const std::string& role) { return role_number(fuel, role, "co2_g_per_km"); }

std::vector<VehicleFuel> add_fuel_metrics(nlohmann::json& metrics, const Session& session,
                                          const std::function<std::string(const std::string&)>& role_of) {
  auto vehicles = vehicle_fuel(session.trips(), session.emission_classes(), session.fuel_in_ml(), role_of, session.vehicle_classes());
  metrics["fuel"] = fuel_json(vehicles, session.emission_classes());
  return vehicles;
}

std::string fuel_csv_header() {
  return "vehicle,role,vtype,depart_s,arrival_s,arrived,distance_m,travel_time_s,time_loss_s,stops,fuel_l,fuel_g,"
         "fuel_l_per_100km,co2_g,co2_g_per_km";
}

std::string fuel_csv_fields(const VehicleFuel& v) {
  auto num = [](double x, int digits) {
    if (!std::isfinite(x)) return std::string();
    char buf[48];
    std::snprintf(buf, sizeof(buf), "%.*f", digits, x);
    return std::string(buf);
  };
  return v.id + "," + v.role + "," + v.vtype + "," + num(v.depart_s, 2) + "," + (v.arrived ? num(v.arrival_s, 2) : "") + "," +
         (v.arrived ? "1" : "0") + "," + num(v.distance_m, 2) + "," + num(v.travel_time_s, 2) + "," + num(v.time_loss_s, 2) + "," +
         std::to_string(v.stops) + "," + num(v.fuel_l, 6) + "," + num(v.fuel_g, 3) + "," + num(v.fuel_l_per_100km(), 3) + "," +
         num(v.co2_g, 3) + "," + num(v.co2_g_per_km(), 3);
}

std::string vehicles_csv(const std::vector<VehicleFuel>& vehicles) {
  std::string out = fuel_csv_header() + "\n";
  for (const auto& v : vehicles) out += fuel_csv_fields(v) + "\n";
  return out;
}

}  // namespace racer::sumo
