// `racer-sumo run` on scenarios nobody here wrote (Debian's sumo-tools: $SUMO_HOME/tools/game) and
// on the built-in on-ramp road: every departing vehicle of a controlled type is driven from its
// departure to its arrival (counted against SUMO's own tripinfo), fleets, penetration, SUMO's
// configured outputs redirected, fuel in every study, and the bad inputs (exit 2, no SUMO process
// left, the user's files byte for byte unchanged).
#include <sys/wait.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <tuple>

#include <gtest/gtest.h>
#include <pugixml.hpp>

#include "common/atomic_file.h"
#include "common/error.h"
#include "control/controller.h"
#include "sim/process.h"
#include "sim/session.h"
#include "study/fleet_catalog.h"
#include "study/mixed.h"
#include "study/scenario_run.h"
#include "study/study.h"
#include "sumo_test_util.h"
#include "../common/run_program.h"

namespace racer::sumo {
namespace {

namespace fs = std::filesystem;
using test::ScratchDir;

fs::path game(const std::string& file) {
  ensure_sumo_home();
  return fs::path(std::getenv("SUMO_HOME")) / "tools" / "game" / file;
}

// Rows of a CSV as column -> value maps.
std::vector<std::map<std::string, std::string>> csv_rows(const std::string& text) {
  std::vector<std::map<std::string, std::string>> rows;
  std::istringstream in(text);
  std::string line;
  std::vector<std::string> header;
  auto split = [](const std::string& l) {
    std::vector<std::string> f;
    std::string cur;
    for (char c : l + ",") {
      if (c == ',') {
        f.push_back(cur);
        cur.clear();
      } else {
        cur += c;
      }
    }
    return f;
  };
  while (std::getline(in, line)) {
    if (header.empty()) {
      header = split(line);
      continue;
    }
    const auto f = split(line);
    std::map<std::string, std::string> row;
    for (std::size_t i = 0; i < header.size() && i < f.size(); ++i) row[header[i]] = f[i];
    rows.push_back(row);
  }
  return rows;
}

fs::path ovrv_file(const fs::path& dir, const nlohmann::json& meta = nlohmann::json::object(), const char* name = "ovrv.json") {
  const auto file = dir / name;
  save_model(file, OvrvModel(test::stable_ovrv()), meta, Overwrite::kYes);
  return file;
}

ScenarioRunOptions run_options(const fs::path& dir, const fs::path& sumocfg, double end_s) {
  ScenarioRunOptions o;
  o.sumocfg = sumocfg;
  o.end_s = end_s;
  o.work_dir = dir / "sumo";
  o.warn = [](const std::string&) {};
  o.note = [](const std::string&) {};
  return o;
}

// Checks the run's core promise against SUMO's own tripinfo: the vehicles racer drove are exactly
// those that departed with `type`, each from its first move to its arrival. (With the safety layer
// a car racer drives carries its type's guard, TYPE_guard, which SUMO's tripinfo then names.)
void expect_driven_from_departure_to_arrival(const ScenarioRunResult& r, const fs::path& tripinfo, const std::string& type,
                                             double dt) {
  const auto trips = read_tripinfo(tripinfo);
  std::size_t of_type = 0, arrived_of_type = 0;
  for (const auto& t : trips) {
    if (t.vtype != type && t.vtype != type + "_guard") continue;
    ++of_type;
    arrived_of_type += t.arrived;
  }
  ASSERT_GT(of_type, 10u);
  const auto rows = csv_rows(r.vehicles_csv);
  std::size_t controlled = 0, arrived = 0;
  for (const auto& row : rows) {
    const bool is_type = row.at("vtype") == type;
    EXPECT_EQ(row.at("role") == "controlled", is_type) << row.at("vehicle");
    if (!is_type) continue;
    ++controlled;
    const double depart = std::stod(row.at("depart_s")), from = std::stod(row.at("control_from_s")), to = std::stod(row.at("control_to_s"));
    // SUMO inserts a vehicle at the end of its departure step: racer commands its first move (the
    // step at depart + dt) and every one after, up to the step in which it arrives.
    EXPECT_NEAR(from, depart + dt, 1e-6) << row.at("vehicle");
    if (row.at("arrived") == "1") {
      ++arrived;
      EXPECT_NEAR(to, std::stod(row.at("arrival_s")), 1e-6) << row.at("vehicle");
    }
    EXPECT_NEAR(std::stod(row.at("controlled_steps")), std::round((to - from) / dt) + 1, 0.5) << row.at("vehicle");
    for (const char* col : {"fuel_l_per_100km", "co2_g_per_km", "distance_m"}) {
      ASSERT_FALSE(row.at(col).empty()) << col;
      EXPECT_TRUE(std::isfinite(std::stod(row.at(col)))) << col;
    }
  }
  EXPECT_EQ(controlled, of_type);
  EXPECT_EQ(arrived, arrived_of_type);
  EXPECT_EQ(r.metrics["controlled_vehicles"].get<std::size_t>(), of_type);
}

void expect_finite_metrics(const nlohmann::json& m) {
  for (const char* k : {"min_gap_m", "min_ttc_s", "steps_per_s", "free_road_share", "envelope_clamped_fraction"}) {
    ASSERT_TRUE(m.contains(k)) << k;
    EXPECT_TRUE(m[k].is_number() && std::isfinite(m[k].get<double>())) << k << " = " << m[k];
  }
  for (const auto& [role, f] : m["fuel"]["by_role"].items()) {
    for (const char* k : {"fuel_l_per_100km", "co2_g_per_km", "fuel_l"}) {
      EXPECT_TRUE(f[k].is_number() && std::isfinite(f[k].get<double>())) << role << " " << k;
    }
    // A car on a motorway: SUMO's HBEFA3 passenger class burns a few litres per 100 km, not 0 or 100.
    EXPECT_GT(f["fuel_l_per_100km"].get<double>(), 2.0) << role;
    EXPECT_LT(f["fuel_l_per_100km"].get<double>(), 40.0) << role;
  }
  for (const char* k : {"throughput_veh_h", "mean_speed_mps"}) EXPECT_TRUE(m["traffic"][k].is_number()) << k;
}

TEST(Run, HighwayEveryPassengerCarIsDrivenFromDepartureToArrival) {
  ScratchDir dir;
  ScenarioRunOptions o = run_options(dir.path(), game("highway.sumocfg"), 150.0);
  o.fleet.push_back(load_fleet_entry("passenger", ovrv_file(dir.path())));
  o.safety.mode = SafetyMode::kSumo;
  std::vector<std::string> notes;
  o.note = [&](const std::string& n) { notes.push_back(n); };
  const ScenarioRunResult r = run_scenario(o);
  const auto& m = r.metrics;
  // The scenario steps 0.2 s; racer runs it at the model's 0.1 s and says so.
  EXPECT_DOUBLE_EQ(m["dt_s"].get<double>(), 0.1);
  EXPECT_DOUBLE_EQ(m["scenario_step_length_s"].get<double>(), 0.2);
  EXPECT_EQ(r.steps, 1500u);
  ASSERT_FALSE(notes.empty());
  EXPECT_NE(notes.back().find("steps 0.200 s; racer runs it at the models' data step, 0.100 s"), std::string::npos) << notes.back();
  // highway's flows have no type: they draw from its DEFAULT_VEHTYPE distribution, whose one member is "passenger".
  EXPECT_EQ(m["departed_by_type"]["passenger"], m["departed"]);
  expect_driven_from_departure_to_arrival(r, dir.path() / "sumo" / "tripinfo.xml", "passenger", 0.1);
  expect_finite_metrics(m);
  // Its additional file writes netstate.xml and tlsstate.xml next to itself: here, into racer's folder.
  EXPECT_TRUE(fs::exists(dir.path() / "sumo" / "outputs" / "netstate.xml"));
  EXPECT_TRUE(fs::exists(dir.path() / "sumo" / "outputs" / "tlsstate.xml"));
  EXPECT_EQ(m["outputs"].size(), 2u);
  EXPECT_GT(m["leader_changes"].get<int>(), 0);  // two merging flows: cut-ins and lane changes happen
  // The safety layer on: no collision, and its counts are reported.
  EXPECT_EQ(m["collisions"], 0);
  EXPECT_EQ(m["safety"], "sumo");
  EXPECT_EQ(m["set_speed"], "road");  // run's default: the ACC is set to the road
  for (const char* k : {"safety_interventions", "handover_share", "own_command_share"}) EXPECT_TRUE(m[k].is_number()) << k;
}

TEST(Run, RampPassengersAreDrivenTrucksStaySumosAndAFleetDrivesBoth) {
  ScratchDir dir;
  {
    ScenarioRunOptions o = run_options(dir.path() / "one", game("ramp.sumocfg"), 150.0);
    o.fleet.push_back(load_fleet_entry("passenger", ovrv_file(dir.path())));
    o.safety.mode = SafetyMode::kSumo;
    const ScenarioRunResult r = run_scenario(o);
    EXPECT_EQ(r.metrics["collisions"], 0);
    expect_driven_from_departure_to_arrival(r, dir.path() / "one" / "sumo" / "tripinfo.xml", "passenger", 0.1);
    expect_finite_metrics(r.metrics);
    EXPECT_GT(r.metrics["departed_by_type"]["truck"].get<int>(), 0);
    EXPECT_GT(r.metrics["fuel"]["by_role"]["human"]["vehicles"].get<int>(), 0);  // the trucks
  }
  // A fleet: one model per vType, each its own controller; each type guarded as itself.
  ScenarioRunOptions o = run_options(dir.path() / "fleet", game("ramp.sumocfg"), 150.0);
  o.fleet.push_back(load_fleet_entry("passenger", ovrv_file(dir.path())));
  o.fleet.push_back(load_fleet_entry("truck", ovrv_file(dir.path(), nlohmann::json::object(), "truck.json")));
  o.safety.mode = SafetyMode::kSumo;
  const ScenarioRunResult r = run_scenario(o);
  EXPECT_EQ(r.metrics["collisions"], 0);
  pugi::xml_document guards;
  ASSERT_TRUE(guards.load_file((dir.path() / "fleet" / "sumo" / "scenario" / "racer_vtypes.add.xml").c_str()));
  const auto truck = guards.child("additional").find_child_by_attribute("vType", "id", "truck_guard");
  ASSERT_TRUE(truck);
  EXPECT_STREQ(truck.attribute("length").as_string(), "12.0");  // the truck's own, as in ramp.rou.xml
  EXPECT_STREQ(truck.attribute("maxSpeed").as_string(), "27.78");
  EXPECT_STREQ(truck.attribute("carFollowModel").as_string(), "Krauss");
  EXPECT_FALSE(truck.attribute("probability"));
  EXPECT_TRUE(guards.child("additional").find_child_by_attribute("vType", "id", "passenger_guard"));
  const auto& fleet = r.metrics["fleet"];
  ASSERT_EQ(fleet.size(), 2u);
  EXPECT_EQ(fleet[0]["departed"], r.metrics["departed_by_type"]["passenger"]);
  EXPECT_EQ(fleet[1]["departed"], r.metrics["departed_by_type"]["truck"]);
  EXPECT_GT(fleet[1]["inference_calls"].get<int>(), 0);
  EXPECT_EQ(r.metrics["controlled_vehicles"], r.metrics["departed"]);
  // Who drove: per fleet entry and over the fleet, every responsible step exactly once.
  const char* classes[] = {"learned", "own_physics", "free_road", "safe_speed_bounded", "handed_to_sumo"};
  std::size_t fleet_sum[5] = {0, 0, 0, 0, 0};
  for (const auto& e : fleet) {
    std::size_t sum = 0;
    for (std::size_t c = 0; c < 5; ++c) {
      sum += e["drivers"][classes[c]].get<std::size_t>();
      fleet_sum[c] += e["drivers"][classes[c]].get<std::size_t>();
    }
    EXPECT_EQ(sum, e["responsible_vehicle_steps"].get<std::size_t>()) << e["type"];
    EXPECT_EQ(e["drivers"]["learned"], 0) << "OVRV is a law";
    EXPECT_EQ(e["drivers"]["handed_to_sumo"], 0) << "a law is never handed over for its state";
    // Why SUMO bounded: exactly one cause per bounded step, in SUMO as on the fake backend.
    std::size_t causes = 0;
    for (std::size_t k = 0; k < kInterventionCauses; ++k) {
      causes += e["drivers"]["interventions_by_cause"][to_string(static_cast<InterventionCause>(k))].get<std::size_t>();
    }
    EXPECT_EQ(causes, e["drivers"]["safe_speed_bounded"].get<std::size_t>()) << e["type"];
  }
  {
    std::size_t causes = 0;
    for (std::size_t k = 0; k < kInterventionCauses; ++k) {
      causes += r.metrics["drivers"]["interventions_by_cause"][to_string(static_cast<InterventionCause>(k))].get<std::size_t>();
    }
    EXPECT_EQ(causes, r.metrics["drivers"]["safe_speed_bounded"].get<std::size_t>());
  }
  for (std::size_t c = 0; c < 5; ++c) EXPECT_EQ(r.metrics["drivers"][classes[c]].get<std::size_t>(), fleet_sum[c]) << classes[c];
  const auto& drivers = r.metrics["drivers"];
  const double following = r.metrics["responsible_vehicle_steps"].get<double>() - drivers["free_road"].get<double>() -
                           drivers["safe_speed_bounded_free_road"].get<double>();
  EXPECT_NEAR(r.metrics["own_command_share"].get<double>(),
              (drivers["learned"].get<double>() + drivers["own_physics"].get<double>()) / following, 1e-12);
  // Naming the distribution drives every type drawn from it.
  ScenarioRunOptions d = run_options(dir.path() / "dist", game("ramp.sumocfg"), 60.0);
  d.fleet.push_back(load_fleet_entry("DEFAULT_VEHTYPE", ovrv_file(dir.path())));
  const ScenarioRunResult rd = run_scenario(d);
  EXPECT_EQ(rd.metrics["controlled_vehicles"], rd.metrics["departed"]);
  EXPECT_GT(rd.metrics["departed_by_type"]["truck"].get<int>(), 0);
  EXPECT_GT(rd.metrics["departed_by_type"]["passenger"].get<int>(), 0);
}

TEST(Run, PenetrationSwitchesAReproducibleNestedShareToACopyOfTheType) {
  ScratchDir dir;
  const auto model = ovrv_file(dir.path());
  auto run = [&](double share, std::uint64_t seed, const std::string& name) {
    ScenarioRunOptions o = run_options(dir.path() / name, game("ramp.sumocfg"), 150.0);
    o.fleet.push_back(load_fleet_entry("acc", model));
    o.share = share;
    o.from_type = "passenger";
    o.seed = seed;
    o.sumo_seed_set = true;
    return run_scenario(o);
  };
  const ScenarioRunResult half = run(0.5, 3, "half"), fifth = run(0.2, 3, "fifth"), again = run(0.5, 3, "again");
  const auto& p = half.metrics["penetration"];
  EXPECT_GT(p["candidates"].get<int>(), 100);
  EXPECT_NEAR(p["realised_share"].get<double>(), 0.5, 0.1);
  auto switched = [](const ScenarioRunResult& r) {
    std::set<std::string> ids;
    for (const auto& row : csv_rows(r.vehicles_csv)) {
      if (row.at("role") == "controlled") {
        EXPECT_EQ(row.at("vtype"), "acc");  // SUMO's tripinfo names the copy
        EXPECT_EQ(row.at("departed_type"), "passenger");
        ids.insert(row.at("vehicle"));
      } else {
        EXPECT_NE(row.at("vtype"), "acc");
      }
    }
    return ids;
  };
  const auto a = switched(half), b = switched(fifth);
  EXPECT_EQ(a, switched(again));  // the same seed, the same vehicles
  EXPECT_EQ(a.size(), p["switched"].get<std::size_t>());
  // Nested: a vehicle equipped at 20 % is equipped at 50 % (when both runs saw it depart).
  std::size_t common = 0;
  for (const auto& id : b) common += a.count(id);
  EXPECT_GE(common, b.size() * 9 / 10);
  expect_finite_metrics(half.metrics);
}

// A fleet of two makes from a catalog (--fleet): each equipped passenger car is switched to one
// make's own copy of the type, drawn from its id (make_draw), driven by that make's model; the
// metrics break the fleet down by make; fuel is also by role and vehicle class (the scenario's
// trucks made vClass truck here, so the human cars are not averaged with them).
TEST(Run, AFleetOfTwoMakesDrivesEachEquippedCarWithItsMakesModel) {
  ScratchDir dir;
  const fs::path scen = dir.path() / "scenario";
  fs::create_directories(scen / "ramp");
  for (const char* f : {"ramp.sumocfg", "ramp/ramp.net.xml", "ramp/ramp.rou.xml", "ramp/ramp_settings.xml", "input_additional.add.xml"}) {
    fs::copy_file(game(f), scen / f);
  }
  std::string routes = read_file(scen / "ramp/ramp.rou.xml");
  routes.replace(routes.find("id=\"truck\""), 0, "vClass=\"truck\" ");
  std::ofstream(scen / "ramp/ramp.rou.xml") << routes;
  // The catalog: two makes with different OVRV laws (both string-stable), a third group without a model.
  const fs::path cat = dir.path() / "catalog";
  nlohmann::json groups = nlohmann::json::array();
  const std::pair<const char*, OvrvParams> makes[] = {{"CAR_A_S", test::stable_ovrv()}, {"CAR_B_L", OvrvParams{0.15, 0.9, 4.0, 1.6}}};
  for (const auto& [id, params] : makes) {
    fs::create_directories(cat / "groups" / id / "models");
    save_model(cat / "groups" / id / "models" / "ovrv_seed0.json", OvrvModel(params), nlohmann::json::object(), Overwrite::kYes);
    const std::string name(id);
    groups.push_back({{"id", name}, {"car", name.substr(0, 5)}, {"setting", name.substr(6)},
                      {"recommended", {{"kind", "ovrv"}, {"seed", 0}, {"file", "groups/" + name + "/models/ovrv_seed0.json"}}}});
  }
  groups.push_back({{"id", "asta_car3"}, {"car", "asta_car3"}, {"setting", ""}, {"recommended", nullptr}});
  std::ofstream(cat / "catalog.json") << nlohmann::json{{"format", "racer-catalog"}, {"version", 1}, {"groups", groups}}.dump(2);
  const FleetCatalog catalog = read_fleet_catalog(cat / "catalog.json", {"CAR_A_S=3", "CAR_B_L=1"});

  ScenarioRunOptions o = run_options(dir.path() / "run", scen / "ramp.sumocfg", 150.0);
  o.fleet = fleet_entries(catalog);
  o.share = 0.5;
  o.from_type = "passenger";
  o.seed = 7;
  o.sumo_seed_set = true;
  o.safety.mode = SafetyMode::kSumo;
  const ScenarioRunResult r = run_scenario(o);
  EXPECT_EQ(r.metrics["collisions"], 0);
  const auto& fleet = r.metrics["fleet"];
  ASSERT_EQ(fleet.size(), 2u);
  std::map<std::string, std::size_t> of_make;
  std::map<std::string, std::string> model_of;
  for (const auto& row : csv_rows(r.vehicles_csv)) {
    if (row.at("role") != "controlled") {
      EXPECT_EQ(row.at("make"), "") << row.at("vehicle");
      continue;
    }
    const std::string& make = row.at("make");
    ++of_make[make];
    // The make is the draw's, the vType the make's copy of passenger, the model the make's file.
    EXPECT_EQ(make, catalog.makes[make_draw(row.at("vehicle"), 7, {3.0, 1.0})].id) << row.at("vehicle");
    EXPECT_EQ(row.at("vtype"), make);
    EXPECT_EQ(row.at("departed_type"), "passenger");
    EXPECT_TRUE(model_of.emplace(make, row.at("model")).first->second == row.at("model")) << "one model per make";
    EXPECT_LT(penetration_draw(row.at("vehicle"), 7), 0.5);
  }
  ASSERT_EQ(of_make.size(), 2u) << "both makes drove";
  EXPECT_GT(of_make["CAR_A_S"], of_make["CAR_B_L"]);  // 3:1
  for (std::size_t i = 0; i < 2; ++i) {
    const auto& e = fleet[i];
    const std::string make = catalog.makes[i].id;
    SCOPED_TRACE(make);
    EXPECT_EQ(e["make"], make);
    EXPECT_EQ(e["type"], make);
    EXPECT_EQ(e["weight"], i == 0 ? 3.0 : 1.0);
    EXPECT_EQ(e["model"], catalog.makes[i].model_file.string());
    EXPECT_EQ(model_of[make], catalog.makes[i].model_file.string());
    EXPECT_EQ(e["departed"].get<std::size_t>(), of_make[make]);
    EXPECT_EQ(e["collisions"], 0);
    EXPECT_GT(e["responsible_vehicle_steps"].get<std::size_t>(), 0u);
    EXPECT_TRUE(e["drivers"].contains("safe_speed_bounded"));
    EXPECT_TRUE(e.contains("interventions") && e.contains("handovers"));
    EXPECT_EQ(e["fuel"]["vehicles"].get<std::size_t>(), of_make[make]);
    EXPECT_GT(e["fuel"]["fuel_l_per_100km"].get<double>(), 2.0);
    EXPECT_GT(e["fuel"]["co2_g_per_km"].get<double>(), 50.0);
  }
  const auto& p = r.metrics["penetration"];
  EXPECT_EQ(p["targets"], nlohmann::json({"CAR_A_S", "CAR_B_L"}));
  EXPECT_EQ(p["switched"].get<std::size_t>(), of_make["CAR_A_S"] + of_make["CAR_B_L"]);
  EXPECT_EQ(r.metrics["controlled_vehicles"], p["switched"]);
  // Fuel by role and class: the controlled are passenger cars, the humans both classes.
  const auto& rc = r.metrics["fuel"]["by_role_class"];
  EXPECT_EQ(rc["controlled"].size(), 1u);
  EXPECT_EQ(rc["controlled"]["passenger"]["vehicles"], r.metrics["fuel"]["by_role"]["controlled"]["vehicles"]);
  EXPECT_GT(rc["human"]["truck"]["vehicles"].get<int>(), 0);
  EXPECT_GT(rc["human"]["passenger"]["vehicles"].get<int>(), 0);
  EXPECT_EQ(rc["human"]["truck"]["vehicles"].get<int>() + rc["human"]["passenger"]["vehicles"].get<int>(),
            r.metrics["fuel"]["by_role"]["human"]["vehicles"].get<int>());
  EXPECT_GT(rc["human"]["truck"]["fuel_l_per_100km"].get<double>(), rc["human"]["passenger"]["fuel_l_per_100km"].get<double>());
  expect_finite_metrics(r.metrics);

  // --control may not name another new type beside the makes.
  ScenarioRunOptions mixed = o;
  mixed.work_dir = dir.path() / "mixed" / "sumo";
  mixed.fleet.push_back(load_fleet_entry("acc", ovrv_file(dir.path())));
  try {
    run_scenario(mixed);
    ADD_FAILURE() << "expected an InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("--fleet gives the penetration targets"), std::string::npos) << e.what();
  }
}

// SUMO's signalised corridor with a third of its cars switched to racer: they stop at red lights
// in both modes (--safety off removes only the car-following safe speed: safety.h), and the steps
// SUMO changed for a light are signal stops, not safety interventions. A car at a constant
// command runs reds under speed mode 0 (measured: 98 crossings in 300 s, safety.h).
TEST(Run, CorridorCarsStopAtRedLightsInBothModesAndSignalStopsAreNoInterventions) {
  ScratchDir dir;
  const auto model = ovrv_file(dir.path());
  for (const SafetyMode mode : {SafetyMode::kOff, SafetyMode::kSumo}) {
    SCOPED_TRACE(to_string(mode));
    ScenarioRunOptions o = run_options(dir.path() / to_string(mode), game("corridor.sumocfg"), 300.0);
    o.fleet.push_back(load_fleet_entry("acc", model));
    o.share = 0.3;
    o.from_type = "DEFAULT_VEHTYPE";
    o.safety.mode = mode;
    const ScenarioRunResult r = run_scenario(o);
    const auto& m = r.metrics;
    EXPECT_GT(m["controlled_vehicles"].get<int>(), 30);
    EXPECT_GT(m["traffic_lights"].get<int>(), 0);
    EXPECT_EQ(m["red_light_violations"], 0);
    EXPECT_EQ(m["collisions"], 0);
    const auto stops = m["signal_stops"].get<std::size_t>();
    EXPECT_GT(stops, 100u) << "the cars that reach a red light first are stopped by it";
    EXPECT_EQ(m["drivers"]["signal_stop"].get<std::size_t>(), stops);
    EXPECT_FALSE(m["drivers"]["interventions_by_cause"].contains("signal"));
    const auto& d = m["drivers"];
    std::size_t sum = 0;
    for (const char* k : {"learned", "own_physics", "free_road", "safe_speed_bounded", "signal_stop", "scheduled_stop", "handed_to_sumo"}) {
      sum += d[k].get<std::size_t>();
    }
    EXPECT_EQ(sum, m["responsible_vehicle_steps"].get<std::size_t>());
    if (mode == SafetyMode::kOff) {
      // No car-following bound without the layer: what SUMO changed was the rules (lights, right of way).
      EXPECT_EQ(d["interventions_by_cause"]["car_following"], 0);
    }
  }
}

// The 0 % run is the scenario its author knows: SUMO's corridor, whose jams SUMO resolves by
// teleporting (6 in its 600 s), gives trip for trip the tripinfo of SUMO alone (unfinished trips
// written alike) when racer keeps the configuration's teleports, its default; without teleports
// (--teleport off) it is another scenario.
TEST(Run, TheZeroPercentRunReproducesSumoAlonesTripsTeleportsIncluded) {
  ScratchDir dir;
  const fs::path scen = dir.path() / "game";
  fs::create_directories(scen / "corridor");
  for (const char* f : {"corridor.sumocfg", "input_additional.add.xml", "corridor/corridor.net.xml", "corridor/corridor.rou.xml",
                        "corridor/corridor.settings.xml"}) {
    fs::copy_file(game(f), scen / f);
  }
  const fs::path alone = dir.path() / "alone_tripinfo.xml";
  const auto sumo = racer::test::run_program("/usr/bin/sumo", {"-c", (scen / "corridor.sumocfg").string(), "--tripinfo-output", alone.string(),
                                                        "--tripinfo-output.write-unfinished", "true", "--no-step-log", "true"},
                                      dir.path());
  ASSERT_EQ(sumo.exit_code, 0) << sumo.err;
  using Trip = std::tuple<double, double, double, bool>;
  auto trips_of = [](const fs::path& f) {
    std::map<std::string, Trip> trips;
    for (const auto& t : read_tripinfo(f)) trips[t.id] = {t.depart_s, t.arrival_s, t.duration_s, t.arrived};
    return trips;
  };
  const auto sumo_alone = trips_of(alone);
  ASSERT_GT(sumo_alone.size(), 200u);
  const auto model = ovrv_file(dir.path());
  for (const bool keep : {true, false}) {
    SCOPED_TRACE(keep ? "teleports as configured" : "no teleports");
    ScenarioRunOptions o = run_options(dir.path() / (keep ? "keep" : "off"), scen / "corridor.sumocfg", -1.0);
    o.fleet.push_back(load_fleet_entry("acc", model));
    o.share = 0.0;
    o.from_type = "DEFAULT_VEHTYPE";
    o.step_length_s = 0.2;  // the scenario's (racer would run it at the model's 0.1 s)
    o.keep_configured_teleports = keep;
    const ScenarioRunResult r = run_scenario(o);
    EXPECT_EQ(r.metrics["ended_by"], "end");
    const auto with_racer = trips_of(o.work_dir / "tripinfo.xml");
    if (keep) {
      EXPECT_GT(r.metrics["teleports"].get<int>(), 0);
      EXPECT_EQ(with_racer, sumo_alone);
    } else {
      EXPECT_EQ(r.metrics["teleports"], 0);
      EXPECT_NE(with_racer, sumo_alone);
    }
  }
}

// A gridlock in a scenario without an end time: a car stopped for good blocks the only lane and
// the cars behind it can neither pass nor teleport. The run ends by the gridlock rule, says so,
// and writes its metrics.
TEST(Run, AGridlockWithoutAnEndEndsTheRunByTheGridlockRule) {
  ScratchDir dir;
  StraightSpec spec;
  spec.length_m = 1000.0;
  spec.speed_limit = 20.0;
  build_straight(dir.path() / "net", spec, VehicleTypeSpec{}, {}, "netconvert");
  std::ofstream(dir.path() / "r.rou.xml") << R"(<routes><vType id="acc" sigma="0"/><route id="r" edges="road"/>
<vehicle id="blocker" route="r" depart="0"><stop lane="road_0" endPos="500" duration="1000000"/></vehicle>
<flow id="f" type="acc" route="r" begin="1" end="30" period="3"/></routes>)";
  std::ofstream(dir.path() / "s.sumocfg") << R"(<configuration><input><net-file value="net/road.net.xml"/>
<route-files value="r.rou.xml"/></input><time><step-length value="0.1"/></time></configuration>)";
  ScenarioRunOptions o = run_options(dir.path(), dir.path() / "s.sumocfg", -1.0);
  o.fleet.push_back(load_fleet_entry("acc", ovrv_file(dir.path())));
  o.keep_configured_teleports = false;
  o.gridlock_s = 60.0;
  std::vector<std::string> warnings;
  o.warn = [&](const std::string& w) { warnings.push_back(w); };
  const ScenarioRunResult r = run_scenario(o);
  EXPECT_EQ(r.metrics["ended_by"], "gridlock");
  const double t_end = r.metrics["duration_s"].get<double>();
  EXPECT_GT(t_end, 60.0);
  EXPECT_LT(t_end, 200.0) << "the queue stands still about a minute after the last car joined it";
  EXPECT_EQ(r.metrics["collisions"], 0);
  EXPECT_EQ(r.metrics["controlled_vehicles"], 10);
  bool said = false;
  for (const auto& w : warnings) said = said || w.find("gridlock") != std::string::npos;
  EXPECT_TRUE(said);
  // A car parked at a stop of its route for good and nobody else for 150 s is no gridlock: the
  // next departure comes (and arrives before the parked car), and the run ends at its end.
  std::ofstream(dir.path() / "r.rou.xml") << R"(<routes><vType id="acc" sigma="0"/><route id="r" edges="road"/>
<vehicle id="parked" route="r" depart="0"><stop lane="road_0" endPos="500" duration="1000000"/></vehicle>
<vehicle id="late" type="acc" route="r" depart="150" arrivalPos="400"/></routes>)";
  ScenarioRunOptions p = run_options(dir.path() / "parked", dir.path() / "s.sumocfg", 300.0);
  p.fleet = o.fleet;
  p.keep_configured_teleports = false;
  p.gridlock_s = 60.0;
  const ScenarioRunResult q = run_scenario(p);
  EXPECT_EQ(q.metrics["ended_by"], "end");
  EXPECT_NEAR(q.metrics["duration_s"].get<double>(), 300.0, 0.2);
}

// SUMO reads gzipped networks, routes and additional files; so does racer: SUMO's ramp with all
// three gzipped (the additional one writes outputs, which racer redirects) runs as the plain one,
// the speed limit read from the gzipped net, and nothing is written beside the user's files.
TEST(Run, GzippedNetRoutesAndAdditionalFilesRunAsThePlainOnes) {
  ScratchDir dir;
  const auto model = ovrv_file(dir.path());
  auto run = [&](const fs::path& cfg, const std::string& name) {
    ScenarioRunOptions o = run_options(dir.path() / name, cfg, 60.0);
    o.fleet.push_back(load_fleet_entry("passenger", model));
    return run_scenario(o);
  };
  const fs::path scen = dir.path() / "gz";
  fs::create_directories(scen / "ramp");
  for (const char* f : {"ramp/ramp.net.xml", "ramp/ramp.rou.xml", "input_additional.add.xml"}) {
    fs::copy_file(game(f), scen / f);
    const auto z = racer::test::run_program("/bin/gzip", {(scen / f).string()}, dir.path());
    ASSERT_EQ(z.exit_code, 0) << z.err;
  }
  std::ofstream(scen / "ramp.sumocfg") << R"(<configuration><input><net-file value="ramp/ramp.net.xml.gz"/>
<route-files value="ramp/ramp.rou.xml.gz"/><additional-files value="input_additional.add.xml.gz"/></input>
<time><begin value="0"/><end value="400"/><step-length value="0.2"/></time></configuration>)";
  std::set<fs::path> before;
  for (const auto& e : fs::recursive_directory_iterator(scen)) before.insert(e.path());
  const ScenarioRunResult gz = run(scen / "ramp.sumocfg", "run_gz");
  const ScenarioRunResult plain = run(game("ramp.sumocfg"), "run_plain");
  EXPECT_GT(gz.metrics["max_speed_limit_mps"].get<double>(), 20.0);
  EXPECT_EQ(gz.metrics["traffic_lights"], plain.metrics["traffic_lights"]);
  EXPECT_EQ(gz.metrics["max_speed_limit_mps"], plain.metrics["max_speed_limit_mps"]);
  EXPECT_EQ(gz.metrics["controlled_vehicles"], plain.metrics["controlled_vehicles"]);
  EXPECT_GT(gz.metrics["controlled_vehicles"].get<int>(), 10);
  EXPECT_EQ(gz.metrics["outputs"].size(), plain.metrics["outputs"].size()) << "the gzipped additional's outputs redirected too";
  std::set<fs::path> after;
  for (const auto& e : fs::recursive_directory_iterator(scen)) after.insert(e.path());
  EXPECT_EQ(after, before) << "nothing written into the scenario folder";
}

// <include href> as SUMO reads it: the ramp's vTypes from a route file included by the route file,
// and its additional outputs from a file in another folder included by the additional file. The
// included vType is driven, the included outputs land in racer's folder (resolved against the
// included file's folder, as SUMO does), and nothing is written beside the user's files.
TEST(Run, IncludedRouteAndAdditionalFilesAreFollowedAndTheirOutputsRedirected) {
  ScratchDir dir;
  const fs::path scen = dir.path() / "inc";
  fs::create_directories(scen / "ramp");
  fs::create_directories(scen / "parts" / "more");
  fs::copy_file(game("ramp/ramp.net.xml"), scen / "ramp/ramp.net.xml");
  std::string routes = read_file(game("ramp/ramp.rou.xml"));
  const auto b = routes.find("<vTypeDistribution"), e = routes.find("</vTypeDistribution>") + std::string("</vTypeDistribution>").size();
  std::ofstream(scen / "parts" / "types.rou.xml") << "<routes>\n" << routes.substr(b, e - b) << "\n</routes>\n";
  routes.replace(b, e - b, "<include href=\"../parts/types.rou.xml\"/>");
  std::ofstream(scen / "ramp" / "ramp.rou.xml") << routes;
  std::ofstream(scen / "parts" / "more" / "outputs.add.xml")
      << R"(<additional><edgeData id="dump" file="netstate.xml" excludeEmpty="true"/></additional>)";
  std::ofstream(scen / "my.add.xml") << R"(<additional><include href="parts/more/outputs.add.xml"/></additional>)";
  std::ofstream(scen / "ramp.sumocfg") << R"(<configuration><input><net-file value="ramp/ramp.net.xml"/>
<route-files value="ramp/ramp.rou.xml"/><additional-files value="my.add.xml"/></input>
<time><begin value="0"/><end value="400"/><step-length value="0.2"/></time></configuration>)";
  std::set<fs::path> before;
  for (const auto& f : fs::recursive_directory_iterator(scen)) before.insert(f.path());
  ScenarioRunOptions o = run_options(dir.path() / "run", scen / "ramp.sumocfg", 60.0);
  o.fleet.push_back(load_fleet_entry("passenger", ovrv_file(dir.path())));
  const ScenarioRunResult r = run_scenario(o);
  EXPECT_GT(r.metrics["controlled_vehicles"].get<int>(), 10) << "the included vType is known and driven";
  bool redirected = false;
  for (const auto& out : r.metrics["outputs"]) {
    if (out.dump().find("netstate.xml") == std::string::npos) continue;
    redirected = true;
    EXPECT_NE(out.dump().find((scen / "parts" / "more" / "netstate.xml").string()), std::string::npos) << out.dump();
  }
  EXPECT_TRUE(redirected) << r.metrics["outputs"].dump();
  std::set<fs::path> after;
  for (const auto& f : fs::recursive_directory_iterator(scen)) after.insert(f.path());
  EXPECT_EQ(after, before) << "nothing written into the scenario folder (the included edgeData's netstate.xml above all)";
}

TEST(Run, OnRampRoadMergesAndEveryCarIsDriven) {
  ScratchDir dir;
  auto model = test::ovrv_through_file(dir.path());
  OnRampOptions o;
  o.common = test::common_options(dir.path());
  o.common.safety.mode = SafetyMode::kSumo;
  o.road.duration_s = 200.0;
  o.warmup_s = 60.0;
  const StudyResult r = run_onramp(model.get(), o);
  const auto& m = r.metrics;
  EXPECT_EQ(m["scenario"], "onramp");
  EXPECT_EQ(m["controlled_vehicles"], m["departed"]);
  EXPECT_GT(m["departed"].get<int>(), 100);
  EXPECT_GT(m["leader_changes"].get<int>(), 0);
  EXPECT_EQ(m["collisions"], 0);
  expect_finite_metrics(m);
  // Ramp vehicles do merge: some of them reach the end of the motorway.
  std::size_t ramp_arrived = 0;
  for (const auto& row : csv_rows(r.vehicles_csv)) ramp_arrived += row.at("vehicle").rfind("ramp", 0) == 0 && row.at("arrived") == "1";
  EXPECT_GT(ramp_arrived, 5u);
  EXPECT_FALSE(r.traces.empty());
}

TEST(Run, ConfiguredOutputsAreProducedInRacersFolderAndItsTripinfoIsReadBack) {
  ScratchDir dir;
  const fs::path scen = dir.path() / "scenario";
  fs::create_directories(scen);
  std::ofstream(scen / "my.sumocfg") << "<configuration>\n  <input>\n    <net-file value=\"" << game("ramp/ramp.net.xml").string()
                                     << "\"/>\n    <route-files value=\"" << game("ramp/ramp.rou.xml").string()
                                     << "\"/>\n  </input>\n  <output>\n    <fcd-output value=\"fcd.xml\"/>\n"
                                        "    <tripinfo-output value=\"out/trips.xml\"/>\n    <summary value=\"summary.xml\"/>\n"
                                        "  </output>\n  <time>\n    <end value=\"60\"/>\n  </time>\n</configuration>\n";
  ScenarioRunOptions o = run_options(dir.path(), scen / "my.sumocfg", -1.0);
  o.fleet.push_back(load_fleet_entry("passenger", ovrv_file(dir.path())));
  const ScenarioRunResult r = run_scenario(o);
  const fs::path out = dir.path() / "sumo" / "outputs";
  for (const auto& f : {out / "fcd.xml", out / "out" / "trips.xml", out / "summary.xml"}) EXPECT_TRUE(fs::exists(f)) << f;
  EXPECT_FALSE(fs::exists(scen / "fcd.xml"));
  EXPECT_FALSE(fs::exists(scen / "out"));
  EXPECT_EQ(std::distance(fs::directory_iterator(scen), fs::directory_iterator()), 1);  // only my.sumocfg
  EXPECT_FALSE(fs::exists(dir.path() / "sumo" / "tripinfo.xml"));  // racer read the configured one
  EXPECT_GT(r.metrics["trip_records"].get<int>(), 10);
  EXPECT_EQ(r.steps, 600u);  // the configuration's end
  expect_driven_from_departure_to_arrival(r, out / "out" / "trips.xml", "passenger", 0.1);
}

TEST(Run, ForcedStepLengthWarnsAboutAModelTrainedAtAnother) {
  ScratchDir dir;
  ScenarioRunOptions o = run_options(dir.path(), game("ramp.sumocfg"), 30.0);
  o.fleet.push_back(load_fleet_entry("passenger", ovrv_file(dir.path(), {{"data", {{"dt", 0.1}}}})));
  o.step_length_s = 0.2;
  std::vector<std::string> warnings;
  o.warn = [&](const std::string& w) { warnings.push_back(w); };
  const ScenarioRunResult r = run_scenario(o);
  EXPECT_DOUBLE_EQ(r.metrics["dt_s"].get<double>(), 0.2);
  EXPECT_EQ(r.steps, 150u);
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_NE(warnings[0].find("learned from data at 0.100 s steps, the run steps 0.200 s"), std::string::npos) << warnings[0];
}

TEST(Run, LibtraciWithSubscriptionsDrivesTheSameRunAsLibsumo) {
  ScratchDir dir;
  const auto model = ovrv_file(dir.path());
  auto run = [&](BackendKind backend, bool subscriptions, const std::string& name) {
    ScenarioRunOptions o = run_options(dir.path() / name, game("ramp.sumocfg"), 60.0);
    o.fleet.push_back(load_fleet_entry("passenger", model));
    o.session.backend = backend;
    o.subscriptions = subscriptions;
    o.sumo_seed_set = true;
    return run_scenario(o);
  };
  const auto a = run(BackendKind::kLibsumo, true, "a"), b = run(BackendKind::kLibtraci, true, "b"),
             c = run(BackendKind::kLibtraci, false, "c");
  EXPECT_EQ(a.vehicles_csv, b.vehicles_csv);
  EXPECT_EQ(a.vehicles_csv, c.vehicles_csv);
  EXPECT_EQ(test::child_processes(), 0);
}

TEST(Run, RacersOwnRoadsWorkInAFolderWithSpecialCharacters) {
  // The platoon's route, detector and network files all name paths inside this folder.
  ScratchDir dir;
  auto model = test::ovrv_through_file(dir.path());
  PlatoonOptions p;
  p.common = test::common_options(dir.path() / "a & b <c> \"d\"");
  p.followers = 2;
  DisturbanceSpec d;
  d.duration_s = 10.0;
  p.profile = builtin_profile(d, 0.1);
  p.common.mixed.enabled = true;  // the route file is then edited (the human vType) as well
  p.common.mixed.share = 0.5;
  const StudyResult r = run_platoon(model.get(), p);
  EXPECT_EQ(r.steps, 100u);
  EXPECT_EQ(r.metrics["collisions"], 0);
  EXPECT_TRUE(fs::exists(p.common.work_dir / "scenario" / "detector.xml"));
}

TEST(Run, EveryStudyReportsFuelByRole) {
  ScratchDir dir;
  auto model = test::ovrv_through_file(dir.path());
  PlatoonOptions p;
  p.common = test::common_options(dir.path() / "platoon");
  p.followers = 4;
  DisturbanceSpec d;
  d.kind = Disturbance::kDip;
  d.start_s = 5.0;
  d.duration_s = 40.0;
  p.profile = builtin_profile(d, 0.1);
  p.warmup_s = 1.0;
  const StudyResult pr = run_platoon(model.get(), p);
  const auto& roles = pr.metrics["fuel"]["by_role"];
  EXPECT_EQ(roles["controlled"]["vehicles"], 4);
  EXPECT_EQ(roles["leader"]["vehicles"], 1);
  EXPECT_GT(roles["controlled"]["fuel_l_per_100km"].get<double>(), 2.0);
  EXPECT_LT(roles["controlled"]["fuel_l_per_100km"].get<double>(), 30.0);
  EXPECT_EQ(csv_rows(pr.vehicles_csv).size(), 5u);
  RingOptions ro;
  ro.common = test::common_options(dir.path() / "ring");
  ro.common.mixed.enabled = true;
  ro.common.mixed.share = 0.5;
  ro.vehicles = 10;
  ro.ring.circumference_m = 300.0;
  ro.duration_s = 30.0;
  ro.perturb_at_s = 5.0;
  const StudyResult rr = run_ring(model.get(), ro);
  // Ring vehicles never arrive: their trips are the unfinished ones, written at the end.
  EXPECT_EQ(rr.metrics["fuel"]["by_role"]["controlled"]["vehicles"], 5);
  EXPECT_EQ(rr.metrics["fuel"]["by_role"]["human"]["vehicles"], 5);
  EXPECT_GT(rr.metrics["fuel"]["by_role"]["all"]["distance_km"].get<double>(), 1.0);
}

// The executable: bad inputs give exit 2 and a clear message, no SUMO process is left behind, and
// the user's scenario folder (with '&', '<', '"' and spaces in its path) is never written to.
class RunCli : public ::testing::Test {
 protected:
  void SetUp() override {
    scen_ = dir_.path() / "user scenario & <x> \"q\"";
    fs::create_directories(scen_ / "ramp");
    for (const char* f : {"ramp/ramp.net.xml", "ramp/ramp.rou.xml", "ramp/ramp_settings.xml", "input_additional.add.xml"}) {
      fs::copy_file(game(f), scen_ / f);
    }
    std::string cfg = read_file(game("ramp.sumocfg"));
    std::ofstream(scen_ / "ramp.sumocfg") << cfg;
    // A vType defined but never used by any vehicle, and a broken configuration next to it.
    std::string routes = read_file(scen_ / "ramp/ramp.rou.xml");
    routes.replace(routes.find("<vTypeDistribution"), 0, "<vType id=\"bus\" length=\"12\" vClass=\"bus\"/>\n    ");
    std::ofstream(scen_ / "ramp/ramp.rou.xml") << routes;
    std::ofstream(scen_ / "broken.sumocfg") << cfg.substr(0, cfg.find("<time>"));
    model_ = ovrv_file(dir_.path());
    slow_model_ = ovrv_file(dir_.path(), {{"envelope", {{"s", {2.0, 60.0}}, {"v", {0.0, 17.5}}, {"r", {-5.0, 5.0}}}}}, "slow.json");
    before_ = snapshot();
  }
  void TearDown() override {
    EXPECT_EQ(snapshot(), before_) << "the user's scenario folder changed";
    EXPECT_EQ(test::child_processes(), 0);
  }
  std::map<std::string, std::string> snapshot() const {
    std::map<std::string, std::string> files;
    for (const auto& e : fs::recursive_directory_iterator(scen_)) {
      if (e.is_regular_file()) files[e.path().string()] = read_file(e.path());
    }
    return files;
  }
  static std::string quote(const fs::path& p) {
    std::string out = "'";
    for (char c : p.string()) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
    return out + "'";
  }
  int run(const std::string& args, const std::string& name) {
    log_ = dir_.path() / (name + ".log");
    const std::string cmd = std::string(RACER_SUMO_CLI) + " run " + args + " --out " + quote(dir_.path() / name) + " > " +
                            quote(log_) + " 2>&1";
    const int rc = std::system(cmd.c_str());
    return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
  }
  std::string log() const { return read_file(log_); }
  ScratchDir dir_;
  fs::path scen_, model_, slow_model_, log_;
  std::map<std::string, std::string> before_;
};

TEST_F(RunCli, RunsAScenarioInAFolderWithSpecialCharacters) {
  ASSERT_EQ(run("--sumocfg " + quote(scen_ / "ramp.sumocfg") + " --control passenger=" + quote(model_) + " --end 40", "ok"), 0) << log();
  const auto m = nlohmann::json::parse(read_file(dir_.path() / "ok" / "metrics.json"));
  EXPECT_GT(m["controlled_vehicles"].get<int>(), 10);
  EXPECT_TRUE(fs::exists(dir_.path() / "ok" / "sumo" / "outputs" / "netstate.xml"));
  EXPECT_TRUE(fs::exists(dir_.path() / "ok" / "vehicles.csv"));
  EXPECT_NE(log().find("controlled:"), std::string::npos) << log();
  // --force protects the outputs.
  EXPECT_EQ(run("--sumocfg " + quote(scen_ / "ramp.sumocfg") + " --control passenger=" + quote(model_) + " --end 40", "ok"), 2);
  EXPECT_NE(log().find("exists"), std::string::npos) << log();
}

TEST_F(RunCli, BadInputIsAClearErrorBeforeTheRun) {
  const std::string cfg = " --sumocfg " + quote(scen_ / "ramp.sumocfg");
  struct Case {
    std::string args, expect;
  };
  const std::vector<Case> cases{
      {" --sumocfg " + quote(scen_ / "missing.sumocfg") + " --control passenger=" + quote(model_), "does not exist"},
      {" --sumocfg " + quote(scen_ / "broken.sumocfg") + " --control passenger=" + quote(model_), "broken.sumocfg:"},
      {cfg + " --control lorry=" + quote(model_), "defines a vType or vTypeDistribution 'lorry' (defined: bus, passenger (in DEFAULT_VEHTYPE)"},
      {cfg + " --control acc=" + quote(model_) + " --share 1.5 --from-type passenger", "--share must be within [0, 1]"},
      {cfg + " --control acc=" + quote(model_) + " --share 0.5 --from-type lorry", "--from-type lorry: the scenario defines no such vType"},
      {cfg + " --control acc=" + quote(model_) + " --share 0.5 --from-type DEFAULT_VEHTYPE", "is a vTypeDistribution"},
      {cfg + " --control passenger", "expected TYPE=MODEL.json"},
      {cfg + " --control " + quote("my acc=" + model_.string()) + " --share 0.5 --from-type passenger", "not a valid SUMO vType id"},
      {cfg + " --control passenger=" + quote(dir_.path() / "none.json"), "no such model file"},
      {cfg + " --control passenger=" + quote(model_) + " --threads 0", "--threads"},
  };
  for (std::size_t i = 0; i < cases.size(); ++i) {
    const auto t0 = std::chrono::steady_clock::now();
    EXPECT_EQ(run(cases[i].args, "bad" + std::to_string(i)), 2) << cases[i].args << "\n" << log();
    EXPECT_NE(log().find(cases[i].expect), std::string::npos) << cases[i].args << "\n" << log();
    EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 20.0);
    EXPECT_FALSE(fs::exists(dir_.path() / ("bad" + std::to_string(i)) / "metrics.json"));
    EXPECT_FALSE(fs::exists(dir_.path() / ("bad" + std::to_string(i)) / "sumo" / "tripinfo.xml")) << "SUMO ran: " << cases[i].args;
  }
  // The broken configuration's message names the line.
  EXPECT_EQ(run(" --sumocfg " + quote(scen_ / "broken.sumocfg") + " --control passenger=" + quote(model_), "broken"), 2);
  EXPECT_NE(log().find("not well-formed XML"), std::string::npos) << log();
}

// --fleet at the command line: a short run of two makes, and each bad input exit 2 with its field.
TEST_F(RunCli, FleetRunsTwoMakesAndItsBadInputIsAClearError) {
  const fs::path cat = dir_.path() / "catalog";
  fs::create_directories(cat / "models");
  fs::copy_file(model_, cat / "models" / "a.json");
  fs::copy_file(slow_model_, cat / "models" / "b.json");
  auto group = [](const std::string& id, const nlohmann::json& file) {
    return nlohmann::json{{"id", id}, {"car", id}, {"setting", ""},
                          {"recommended", file.is_null() ? file : nlohmann::json{{"kind", "ovrv"}, {"seed", 0}, {"file", file}}}};
  };
  std::ofstream(cat / "catalog.json") << nlohmann::json{{"format", "racer-catalog"}, {"version", 1},
                                                        {"groups", {group("make_a", "models/a.json"), group("make_b", "models/b.json"),
                                                                    group("none", nullptr)}}}.dump();
  std::ofstream(cat / "broken.json") << "{\"format\": \"racer-catalog\", \"version\": 1, \"groups\": [";
  // A make named like one of the scenario's types (ramp.sumocfg defines "truck").
  std::ofstream(cat / "clash.json") << nlohmann::json{{"format", "racer-catalog"}, {"version", 1},
                                                      {"groups", {group("make_a", "models/a.json"), group("truck", "models/b.json")}}}.dump();
  const std::string cfg = " --sumocfg " + quote(scen_ / "ramp.sumocfg");
  const std::string fleet = " --fleet " + quote(cat / "catalog.json");
  const std::string pen = " --share 0.5 --from-type passenger --seed 2";
  ASSERT_EQ(run(cfg + fleet + " --fleet-weights make_a=1,make_b=1" + pen + " --end 60", "ok"), 0) << log();
  const auto m = nlohmann::json::parse(read_file(dir_.path() / "ok" / "metrics.json"));
  ASSERT_EQ(m["fleet"].size(), 2u);
  EXPECT_EQ(m["fleet"][1]["make"], "make_b");
  std::set<std::string> makes;
  for (const auto& row : csv_rows(read_file(dir_.path() / "ok" / "vehicles.csv"))) {
    if (row.at("role") == "controlled") makes.insert(row.at("make"));
  }
  EXPECT_EQ(makes, (std::set<std::string>{"make_a", "make_b"}));
  EXPECT_NE(log().find("make make_b (weight 1.00"), std::string::npos) << log();
  struct Case {
    std::string args, expect;
  };
  const std::vector<Case> cases{
      {cfg + fleet, "--fleet: a fleet of makes is a penetration run: add --share P --from-type T"},
      {cfg + fleet + pen + " --control acc=" + quote(model_), "--fleet gives the penetration targets (one per make): --control acc"},
      {cfg + " --fleet " + quote(cat / "broken.json") + pen, "broken.json: not valid JSON"},
      {cfg + " --fleet " + quote(cat / "missing.json") + pen, "no such catalog file"},
      {cfg + fleet + pen + " --fleet-weights make_c=1", "no group 'make_c' (groups: make_a, make_b, none)"},
      {cfg + fleet + pen + " --fleet-weights none=2", "groups[2].recommended"},
      {cfg + fleet + pen + " --fleet-weights make_a=0,make_b=0", "every make's weight is 0"},
      {cfg + fleet + pen + " --fleet-weights make_a=-2", "finite number >= 0"},
      {cfg + " --fleet-weights make_a=1" + pen + " --control acc=" + quote(model_), "--fleet-weights needs --fleet"},
      {cfg + " --fleet " + quote(cat / "clash.json") + pen, "the make 'truck' has the id of a vType"},
  };
  for (std::size_t i = 0; i < cases.size(); ++i) {
    EXPECT_EQ(run(cases[i].args, "bad" + std::to_string(i)), 2) << cases[i].args << "\n" << log();
    EXPECT_NE(log().find(cases[i].expect), std::string::npos) << cases[i].args << "\n" << log();
    EXPECT_FALSE(fs::exists(dir_.path() / ("bad" + std::to_string(i)) / "sumo" / "tripinfo.xml")) << "SUMO ran: " << cases[i].args;
  }
}

TEST_F(RunCli, SumoRejectingTheScenarioIsExit2AndLeavesNoProcessOverLibtraci) {
  // A route over an edge the network lacks: only SUMO finds that out, when it loads.
  std::ofstream(scen_ / "bad.rou.xml") << "<routes>\n  <route id=\"r\" edges=\"no_such_edge\"/>\n  <vehicle id=\"v\" route=\"r\" depart=\"0\"/>\n</routes>\n";
  std::ofstream(scen_ / "bad.sumocfg") << "<configuration><input><net-file value=\"ramp/ramp.net.xml\"/><route-files value=\"bad.rou.xml\"/>"
                                          "</input></configuration>\n";
  before_ = snapshot();
  EXPECT_EQ(run("--sumocfg " + quote(scen_ / "bad.sumocfg") + " --backend libtraci --control DEFAULT_VEHTYPE=" + quote(model_), "sumo"), 2);
  EXPECT_NE(log().find("no_such_edge"), std::string::npos) << log();
}

TEST_F(RunCli, WarnsAboutATypeThatNeverDepartedAndAModelTooSlowForTheRoads) {
  ASSERT_EQ(run("--sumocfg " + quote(scen_ / "ramp.sumocfg") + " --control bus=" + quote(model_) + " --control passenger=" +
                    quote(slow_model_) + " --end 20",
                "warn"),
            0)
      << log();
  EXPECT_NE(log().find("--control bus: the scenario defines this type, but no vehicle of it departed"), std::string::npos) << log();
  // The envelope check, with the numbers: trained up to 17.5 m/s, roads at 33.3 m/s.
  EXPECT_NE(log().find("fastest lane (edge 'gneE11', 33.3 m/s) at the desired speed of 'passenger' (speedFactor 1.00, maxSpeed included): v = 33.3 m/s"),
            std::string::npos)
      << log();
  EXPECT_NE(log().find("trained v 0.0-17.5 m/s"), std::string::npos) << log();
  EXPECT_NE(log().find("OpenACC"), std::string::npos) << log();
  const auto m = nlohmann::json::parse(read_file(dir_.path() / "warn" / "metrics.json"));
  EXPECT_EQ(m["warnings"].size(), 2u);
}

}  // namespace
}  // namespace racer::sumo

namespace racer::sumo {
namespace {

TEST_F(RunCli, SweepOnTheUsersScenarioRunsPenetrationByModelBySeedWithFuel) {
  const auto out = dir_.path() / "sweep";
  const std::string cmd = std::string(RACER_SUMO_CLI) + " sweep --sumocfg " + quote(scen_ / "ramp.sumocfg") +
                          " --from-type passenger --model ovrv=" + quote(model_) +
                          " --penetrations 0,50 --seeds 1 --scenario-end 90 --plot-script none --jobs 2 --out " + quote(out);
  auto sh = [&](const std::string& c, const std::string& name) {
    log_ = dir_.path() / (name + ".log");
    const int rc = std::system((c + " > " + quote(log_) + " 2>&1").c_str());
    return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
  };
  ASSERT_EQ(sh(cmd + " --dry-run", "dry"), 0) << log();
  const std::string dry = log();
  for (const char* job : {"ramp:human:0:0", "ramp:ovrv:50:0", "ramp:sumo-acc:50:0"}) EXPECT_NE(dry.find(job), std::string::npos) << dry;
  ASSERT_EQ(sh(cmd, "sweep"), 0) << log();
  const auto rows = csv_rows(read_file(out / "runs.csv"));
  ASSERT_EQ(rows.size(), 3u);
  for (const auto& r : rows) {
    EXPECT_EQ(r.at("scenario"), "ramp");
    EXPECT_GT(std::stod(r.at("fuel_l_100km")), 2.0) << r.at("model");
    EXPECT_GT(std::stod(r.at("throughput_veh_h")), 500.0) << r.at("model");
    if (r.at("model") != "human") {
      EXPECT_GT(std::stod(r.at("fuel_l_100km_equipped")), 2.0) << r.at("model");
    }
  }
  EXPECT_NE(read_file(out / "aggregate.csv").find("fuel_l_100km_human_mean"), std::string::npos);
  EXPECT_NE(read_file(out / "report.md").find("### fuel_l_100km"), std::string::npos);
  // Resumed: nothing left to do.
  ASSERT_EQ(sh(cmd + " --dry-run", "dry2"), 0);
  EXPECT_EQ(log(), "");
  // A --from-type the scenario lacks: an error before any run.
  const std::string bad = std::string(RACER_SUMO_CLI) + " sweep --sumocfg " + quote(scen_ / "ramp.sumocfg") + " --from-type lorry --model ovrv=" +
                          quote(model_) + " --plot-script none --out " + quote(dir_.path() / "bad_sweep");
  EXPECT_EQ(sh(bad, "bad_sweep"), 2) << log();
  EXPECT_NE(log().find("--from-type lorry"), std::string::npos) << log();
  EXPECT_FALSE(fs::exists(dir_.path() / "bad_sweep" / "runs.csv"));
}

// sweep --fleet: the fleet is one model column, each make's interventions, hand-overs and fuel go
// to makes.csv and the report's section by make; a changed make model is a changed fingerprint.
TEST_F(RunCli, SweepWithAFleetBreaksTheReportDownByMake) {
  const fs::path cat = dir_.path() / "catalog";
  fs::create_directories(cat / "models");
  save_model(cat / "models" / "a.json", OvrvModel(test::stable_ovrv()), nlohmann::json::object(), Overwrite::kYes);
  save_model(cat / "models" / "b.json", OvrvModel(OvrvParams{0.15, 0.9, 4.0, 1.6}), nlohmann::json::object(), Overwrite::kYes);
  auto group = [](const std::string& id, const std::string& file) {
    return nlohmann::json{{"id", id}, {"car", id}, {"setting", ""}, {"recommended", {{"kind", "ovrv"}, {"seed", 0}, {"file", file}}}};
  };
  std::ofstream(cat / "catalog.json") << nlohmann::json{{"format", "racer-catalog"}, {"version", 1},
                                                        {"groups", {group("make_a", "models/a.json"), group("make_b", "models/b.json")}}}.dump();
  const auto out = dir_.path() / "sweep";
  const std::string base = std::string(RACER_SUMO_CLI) + " sweep --sumocfg " + quote(scen_ / "ramp.sumocfg") +
                           " --from-type passenger --no-sumo-acc --penetrations 0,50 --seeds 2 --scenario-end 60 --plot-script none --jobs 2";
  const std::string cmd = base + " --fleet mix=" + quote(cat / "catalog.json") + " --fleet-weights make_a=1,make_b=1 --out " + quote(out);
  auto sh = [&](const std::string& c, const std::string& name) {
    log_ = dir_.path() / (name + ".log");
    const int rc = std::system((c + " > " + quote(log_) + " 2>&1").c_str());
    return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
  };
  ASSERT_EQ(sh(cmd, "sweep"), 0) << log();
  const auto runs = csv_rows(read_file(out / "runs.csv"));
  ASSERT_EQ(runs.size(), 4u);  // human and mix, 2 seeds each
  const auto makes = csv_rows(read_file(out / "makes.csv"));
  ASSERT_EQ(makes.size(), 4u);  // two makes in each of the two 50 % runs
  std::map<std::string, double> vehicles;
  for (const auto& r : makes) {
    EXPECT_EQ(r.at("model"), "mix");
    EXPECT_EQ(r.at("penetration"), "50");
    vehicles[r.at("make")] += std::stod(r.at("vehicles"));
    EXPECT_GT(std::stod(r.at("fuel_l_100km")), 2.0);
    EXPECT_TRUE(std::isfinite(std::stod(r.at("safety_interventions"))));
    EXPECT_FALSE(r.at("handovers").empty());
    // Who drove each make's steps: shares of its vehicle-steps that add up to one.
    double shares = 0.0;
    for (const char* k : {"learned_share", "own_physics_share", "free_road_share", "safe_speed_bounded_share",
                          "handed_to_sumo_share"}) {
      const double x = std::stod(r.at(k));
      EXPECT_TRUE(x >= 0.0 && x <= 1.0) << k << " " << x;
      shares += x;
    }
    EXPECT_GT(shares, 0.0);
  }
  EXPECT_GT(vehicles["make_a"], 0.0);
  EXPECT_GT(vehicles["make_b"], 0.0);
  const auto agg = csv_rows(read_file(out / "makes_aggregate.csv"));
  ASSERT_EQ(agg.size(), 2u);
  EXPECT_EQ(agg[0].at("runs"), "2");
  const std::string report = read_file(out / "report.md");
  EXPECT_NE(report.find("## By make"), std::string::npos) << report;
  EXPECT_NE(report.find("| 50 % | make_b |"), std::string::npos) << report;
  // The driver layer's tables count the fleet as racer-driven, not as a model that never drove.
  const auto pooled = report.find("| mix | ");
  EXPECT_NE(pooled, std::string::npos) << report;
  // Resumed: nothing to do; a make retrained: the fleet's runs again (the human runs stay).
  ASSERT_EQ(sh(cmd + " --dry-run", "dry"), 0);
  EXPECT_EQ(log(), "");
  save_model(cat / "models" / "b.json", OvrvModel(OvrvParams{0.15, 0.9, 4.0, 1.7}), nlohmann::json::object(), Overwrite::kYes);
  ASSERT_EQ(sh(cmd + " --dry-run", "dry2"), 0);
  EXPECT_NE(log().find("ramp:mix:50:0"), std::string::npos) << log();
  EXPECT_EQ(log().find("ramp:human:0:0"), std::string::npos) << log();
  // Bad input: exit 2 before any run.
  const std::vector<std::pair<std::string, std::string>> bad{
      {base + " --fleet " + quote(cat / "catalog.json") + " --fleet-weights make_c=1", "no group 'make_c'"},
      {base + " --fleet " + quote(cat / "catalog.json") + " --scenarios platoon", "not the platoon"},
      {base + " --fleet-weights make_a=1", "--fleet-weights needs --fleet"},
  };
  for (std::size_t i = 0; i < bad.size(); ++i) {
    const auto where = dir_.path() / ("bad_fleet_sweep" + std::to_string(i));
    EXPECT_EQ(sh(bad[i].first + " --out " + quote(where), "bad" + std::to_string(i)), 2) << bad[i].first << "\n" << log();
    EXPECT_NE(log().find(bad[i].second), std::string::npos) << log();
    EXPECT_FALSE(fs::exists(where / "runs.csv"));
  }
  // The built-in on-ramp takes a fleet too: each equipped vehicle one make, per make in makes.csv.
  const auto onramp = dir_.path() / "onramp";
  ASSERT_EQ(sh(std::string(RACER_SUMO_CLI) + " sweep --scenarios onramp --no-sumo-acc --penetrations 50 --seeds 1 " +
                   "--onramp-duration 90 --onramp-warmup 10 --plot-script none --fleet mix=" + quote(cat / "catalog.json") +
                   " --out " + quote(onramp),
               "onramp"),
            0)
      << log();
  std::set<std::string> onramp_makes;
  for (const auto& r : csv_rows(read_file(onramp / "makes.csv"))) {
    EXPECT_EQ(r.at("scenario"), "onramp");
    if (std::stod(r.at("vehicles")) > 0) onramp_makes.insert(r.at("make"));
    EXPECT_EQ(r.at("collisions"), "0");
  }
  EXPECT_EQ(onramp_makes, (std::set<std::string>{"make_a", "make_b"}));
  // And the ring and the bottleneck (study/road_drivers.h): one controller per make, each equipped
  // vehicle the make make_draw picks; 0 % is SUMO's alone, 100 % every car one of the makes.
  const auto roads = dir_.path() / "roads";
  ASSERT_EQ(sh(std::string(RACER_SUMO_CLI) + " sweep --scenarios ring,bottleneck --no-sumo-acc --penetrations 0,100 --seeds 1 " +
                   "--ring-duration 60 --bottleneck-duration 120 --bottleneck-warmup 20 --plot-script none --fleet mix=" +
                   quote(cat / "catalog.json") + " --out " + quote(roads),
               "roads"),
            0)
      << log();
  std::map<std::string, std::set<std::string>> road_makes;
  for (const auto& r : csv_rows(read_file(roads / "makes.csv"))) {
    EXPECT_EQ(r.at("penetration"), "100");
    if (std::stod(r.at("vehicles")) > 0) road_makes[r.at("scenario")].insert(r.at("make"));
    EXPECT_EQ(r.at("collisions"), "0") << r.at("scenario") << " " << r.at("make");
    EXPECT_FALSE(r.at("learned_share").empty());
  }
  EXPECT_EQ(road_makes["ring"], (std::set<std::string>{"make_a", "make_b"}));
  EXPECT_EQ(road_makes["bottleneck"], (std::set<std::string>{"make_a", "make_b"}));
  // The fleet's run drove every equipped car: 22 on the ring, in the two makes' counts.
  double ring_vehicles = 0.0;
  for (const auto& r : csv_rows(read_file(roads / "makes.csv"))) {
    if (r.at("scenario") == "ring") ring_vehicles += std::stod(r.at("vehicles"));
  }
  EXPECT_EQ(ring_vehicles, 22.0);
}

}  // namespace
}  // namespace racer::sumo
