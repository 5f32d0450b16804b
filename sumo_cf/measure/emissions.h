#pragma once
// Fuel, CO2 and travel time per vehicle and by role, from SUMO's own emission model: every session
// equips every vehicle with an emissions device and records its trip (sim/session.h), so the
// numbers are SUMO's for the vType's emissionClass (racer's generated vTypes name SUMO's passenger
// default, HBEFA3/PC_G_EU4, explicitly; a user's vTypes keep theirs).
//
// SUMO 1.15 reports fuel as a mass (mg). Litres use the densities SUMO itself applies with
// --emissions.volumetric-fuel: 742 g/l for gasoline and 836 g/l for diesel classes (HBEFA 3.1,
// PHEMlight), 790 g/l for the old HBEFA 2.1 classes; a class counts as diesel when its name says
// so (`_D_`, a trailing `_D`, or a heavy-duty HDV/bus/coach class). Electric classes burn no fuel.
#include <functional>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "sim/session.h"

namespace racer::sumo {

// Grams per litre of the fuel of `emission_class` (see above).
double fuel_density_g_per_l(const std::string& emission_class);

struct VehicleFuel {
  std::string id, role, vtype;
  std::string vclass;  // SUMO's vClass of its vType (passenger, truck, ...); empty where not known
  double depart_s = 0.0, arrival_s = -1.0;
  bool arrived = false;
  double distance_m = 0.0, travel_time_s = 0.0, time_loss_s = 0.0, waiting_time_s = 0.0;
  int stops = 0;
  double fuel_g = 0.0, fuel_l = 0.0, co2_g = 0.0;
  double fuel_l_per_100km() const;  // NaN for a vehicle that drove less than 1 m
  double co2_g_per_km() const;
};

// One row per trip; `role_of` names each vehicle's role (e.g. "controlled", "equipped", "human",
// "leader"); vehicles it gives "" are left out. `vehicle_classes`: vType -> vClass (Session's).
std::vector<VehicleFuel> vehicle_fuel(const std::vector<TripRecord>& trips, const std::map<std::string, std::string>& emission_classes,
                                      bool fuel_in_ml, const std::function<std::string(const std::string& id)>& role_of,
                                      const std::map<std::string, std::string>& vehicle_classes = {});

// {"by_role": {role: {...}, ..., "all": {...}}, "density_g_per_l": {vtype: d}, "emission_classes": {...}}
// with, per role: vehicles, arrived, distance_km, fuel_l, fuel_g, fuel_l_per_100km and co2_g_per_km
// (totals over totals: the fleet's consumption per distance), co2_kg, mean_travel_time_s and
// mean_time_loss_s (arrived vehicles only; null without any). Where the vehicles' vClass is known,
// also "by_role_class": {role: {vClass: the same numbers}} (roles and "all"), so a role's fuel is
// compared with another's class by class: a truck among the humans is no car's fuel.
nlohmann::json fuel_json(const std::vector<VehicleFuel>& vehicles, const std::map<std::string, std::string>& emission_classes);

// The roles a penetration study groups by: "equipped" covers model-driven and SUMO-ACC vehicles.
double fleet_fuel_l_per_100km(const nlohmann::json& fuel, const std::string& role);  // NaN if absent
double fleet_co2_g_per_km(const nlohmann::json& fuel, const std::string& role);

// The per-vehicle CSV every study writes (vehicles.csv): these columns, one row per vehicle.
std::string fuel_csv_header();  // vehicle,role,vtype,depart_s,...,co2_g_per_km (no newline)
std::string fuel_csv_fields(const VehicleFuel& v);
std::string vehicles_csv(const std::vector<VehicleFuel>& vehicles);

// The same fuel numbers, computed from a study's trips, into metrics["fuel"]; role_of as above.
// Returns the per-vehicle rows (for vehicles.csv).
std::vector<VehicleFuel> add_fuel_metrics(nlohmann::json& metrics, const Session& session,
                                          const std::function<std::string(const std::string& id)>& role_of);

}  // namespace racer::sumo
