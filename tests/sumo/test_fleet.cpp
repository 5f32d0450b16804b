// Fleets of several car makes (racer-sumo run --fleet): the make draw (study/mixed.h) and the
// catalog reader (study/fleet_catalog.h); the real-SUMO run of a two-make fleet is in test_run.cpp.
#include <cmath>
#include <fstream>
#include <map>
#include <set>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "common/error.h"
#include "measure/emissions.h"
#include "models/ovrv.h"
#include "runtime/model_file.h"
#include "study/fleet_catalog.h"
#include "study/mixed.h"
#include "sumo_test_util.h"

namespace racer::sumo {
namespace {

namespace fs = std::filesystem;
using test::ScratchDir;

std::string id_of(int i) { return "flow_" + std::to_string(i % 7) + "." + std::to_string(i); }

TEST(MakeDraw, FixedByIdAndSeedWhateverTheOrderOfDeparture) {
  const std::vector<double> w{1.0, 2.0, 1.0};
  std::map<std::string, std::size_t> forward, backward;
  const int n = 2000;
  for (int i = 0; i < n; ++i) forward[id_of(i)] = make_draw(id_of(i), 5, w);
  for (int i = n - 1; i >= 0; --i) backward[id_of(i)] = make_draw(id_of(i), 5, w);
  EXPECT_EQ(forward, backward);
  // Another seed draws other makes (for some vehicles): the seed is part of the draw.
  int differ = 0;
  for (int i = 0; i < n; ++i) differ += make_draw(id_of(i), 6, w) != forward[id_of(i)];
  EXPECT_GT(differ, n / 4);
}

TEST(MakeDraw, AVehicleKeepsItsMakeAtEveryPenetrationAndTheDrawIsIndependentOfIt) {
  // The run's rule (scenario_run.cpp take_on): equipped when penetration_draw < P, then make_draw.
  const std::vector<double> w{1.0, 1.0};
  const int n = 20000;
  std::map<std::string, std::size_t> at20, at40;
  int first_of_equipped20 = 0;
  for (int i = 0; i < n; ++i) {
    const std::string id = id_of(i);
    const double u = penetration_draw(id, 9);
    if (u < 0.4) at40[id] = make_draw(id, 9, w);
    if (u < 0.2) {
      at20[id] = make_draw(id, 9, w);
      first_of_equipped20 += at20[id] == 0;
    }
  }
  ASSERT_GT(at20.size(), 3000u);
  for (const auto& [id, make] : at20) {
    ASSERT_TRUE(at40.count(id)) << id << ": equipped at 20 % but not at 40 %";
    EXPECT_EQ(at40.at(id), make) << id;
  }
  // Independent of the penetration draw: the equipped at 20 % (low draws) are half of each make.
  EXPECT_NEAR(first_of_equipped20 / static_cast<double>(at20.size()), 0.5, 0.03);
}

TEST(MakeDraw, WeightsAreRespectedAndAZeroWeightIsNeverDrawn) {
  const std::vector<double> w{3.0, 0.0, 1.0};
  std::size_t count[3] = {0, 0, 0};
  const int n = 10000;
  for (int i = 0; i < n; ++i) ++count[make_draw("veh" + std::to_string(i), 0, w)];
  EXPECT_EQ(count[1], 0u);
  // 3:1, i.e. 7500 of 10000: a binomial standard deviation of 43, so 3 % is over 6 of them.
  EXPECT_NEAR(count[0] / static_cast<double>(n), 0.75, 0.03);
  EXPECT_NEAR(count[2] / static_cast<double>(n), 0.25, 0.03);
  // A single make with a weight, among zeros, is every vehicle's.
  for (int i = 0; i < 500; ++i) EXPECT_EQ(make_draw("v" + std::to_string(i), 1, {0.0, 0.0, 2.5}), 2u);
  EXPECT_THROW(make_draw("v", 0, {0.0, 0.0}), InputError);
  EXPECT_THROW(make_draw("v", 0, {}), InputError);
  EXPECT_THROW(make_draw("v", 0, {1.0, -1.0}), InputError);
  EXPECT_THROW(make_draw("v", 0, {1.0, std::nan("")}), InputError);
  EXPECT_THROW(make_draw("v", 0, {1.0, INFINITY}), InputError);
}

// A catalog folder as racer-train catalog lays it out: groups/ID/models/FILE, paths relative.
class Catalog : public ::testing::Test {
 protected:
  void SetUp() override {
    for (const char* g : {"BMW_I3_S", "TESLA_L"}) {
      fs::create_directories(dir_.path() / "groups" / g / "models");
      save_model(dir_.path() / "groups" / g / "models" / "ovrv.json", OvrvModel(test::stable_ovrv()), nlohmann::json::object(),
                 Overwrite::kYes);
    }
  }
  static nlohmann::json group(const std::string& id, bool with_model = true) {
    nlohmann::json g{{"id", id}, {"car", id.substr(0, id.rfind('_'))}, {"setting", id.substr(id.rfind('_') + 1)}};
    g["recommended"] = with_model ? nlohmann::json{{"kind", "ovrv"}, {"seed", 0}, {"file", "groups/" + id + "/models/ovrv.json"}}
                                  : nlohmann::json(nullptr);
    return g;
  }
  nlohmann::json good() const {
    return {{"format", "racer-catalog"},
            {"version", 1},
            {"groups", {group("BMW_I3_S"), group("TESLA_L"), group("asta_car3", false)}}};
  }
  fs::path write(const nlohmann::json& j, const std::string& name = "catalog.json") const {
    const auto f = dir_.path() / name;
    std::ofstream(f) << j.dump(2);
    return f;
  }
  // The InputError's message and field for reading `file` with `weights`.
  static std::pair<std::string, std::string> error_of(const fs::path& file, const std::vector<std::string>& weights = {}) {
    try {
      read_fleet_catalog(file, weights);
    } catch (const InputError& e) {
      EXPECT_EQ(e.file(), file.string()) << e.what();
      return {e.what(), e.field()};
    }
    ADD_FAILURE() << "expected an InputError for " << file;
    return {};
  }
  ScratchDir dir_;
};

TEST_F(Catalog, ReadsTheGroupsWithAModelWeighingOneEachByDefault) {
  const auto c = read_fleet_catalog(write(good()));
  ASSERT_EQ(c.makes.size(), 2u);  // asta_car3 has no recommended model
  EXPECT_EQ(c.makes[0].id, "BMW_I3_S");
  EXPECT_EQ(c.makes[0].car, "BMW_I3");
  EXPECT_EQ(c.makes[0].setting, "S");
  EXPECT_EQ(c.makes[0].kind, "ovrv");
  EXPECT_EQ(c.makes[0].model_file, dir_.path() / "groups/BMW_I3_S/models/ovrv.json");  // relative to the catalog
  EXPECT_EQ(c.makes[0].weight, 1.0);
  EXPECT_EQ(c.makes[1].weight, 1.0);
  const auto w = read_fleet_catalog(write(good()), split_weight_specs({"BMW_I3_S=3,TESLA_L=1", "asta_car3=0"}));
  ASSERT_EQ(w.makes.size(), 2u);
  EXPECT_EQ(w.makes[0].weight, 3.0);
  const auto one = read_fleet_catalog(write(good()), {"TESLA_L=0"});  // W = 0 leaves a make out
  ASSERT_EQ(one.makes.size(), 1u);
  EXPECT_EQ(one.makes[0].id, "BMW_I3_S");
  // Each make is a fleet entry named after it, its model loaded.
  const auto entries = fleet_entries(w);
  ASSERT_EQ(entries.size(), 2u);
  EXPECT_EQ(entries[1].type, "TESLA_L");
  EXPECT_EQ(entries[1].make, "TESLA_L");
  EXPECT_EQ(entries[0].weight, 3.0);
  ASSERT_TRUE(entries[0].model);
  EXPECT_EQ(entries[0].model->kind(), "ovrv");
}

TEST_F(Catalog, EveryBadInputIsAnInputErrorNamingTheFileAndField) {
  struct Case {
    std::string name;
    nlohmann::json doc;
    std::vector<std::string> weights;
    std::string field, says;
  };
  auto with = [&](auto change) {
    nlohmann::json j = good();
    change(j);
    return j;
  };
  const std::vector<Case> cases{
      {"format", with([](auto& j) { j["format"] = "racer-model"; }), {}, "format", "expected 'racer-catalog'"},
      {"noformat", with([](auto& j) { j.erase("format"); }), {}, "format", "missing"},
      {"version", with([](auto& j) { j["version"] = 2; }), {}, "version", "reads version 1"},
      {"groups", with([](auto& j) { j.erase("groups"); }), {}, "groups", "missing"},
      {"groupsobj", with([](auto& j) { j["groups"] = nlohmann::json::object(); }), {}, "groups", "must be an array"},
      {"id", with([](auto& j) { j["groups"][1].erase("id"); }), {}, "groups[1].id", "missing"},
      {"idtype", with([](auto& j) { j["groups"][0]["id"] = 4; }), {}, "groups[0].id", "must be a string"},
      {"idbad", with([](auto& j) { j["groups"][0]["id"] = "BMW I3"; }), {}, "groups[0].id", "not a valid SUMO vType id"},
      {"iddup", with([](auto& j) { j["groups"][1]["id"] = "BMW_I3_S"; }), {}, "groups[1].id", "an earlier group"},
      {"car", with([](auto& j) { j["groups"][0].erase("car"); }), {}, "groups[0].car", "missing"},
      {"setting", with([](auto& j) { j["groups"][2].erase("setting"); }), {}, "groups[2].setting", "missing"},
      {"rec", with([](auto& j) { j["groups"][0].erase("recommended"); }), {}, "groups[0].recommended", "missing"},
      {"rectype", with([](auto& j) { j["groups"][0]["recommended"] = "x.json"; }), {}, "groups[0].recommended", "object or null"},
      {"file", with([](auto& j) { j["groups"][1]["recommended"].erase("file"); }), {}, "groups[1].recommended.file", "missing"},
      {"kind", with([](auto& j) { j["groups"][1]["recommended"].erase("kind"); }), {}, "groups[1].recommended.kind", "missing"},
      {"nofile", with([](auto& j) { j["groups"][1]["recommended"]["file"] = "groups/none.json"; }), {}, "groups[1].recommended.file",
       "no such model file"},
      {"nomodel", with([](auto& j) { j["groups"] = nlohmann::json::array({group("x_y", false)}); }), {}, "groups",
       "no group has a recommended model"},
      {"unknown", good(), {"BMW_I3=2"}, "--fleet-weights", "no group 'BMW_I3' (groups: BMW_I3_S, TESLA_L, asta_car3)"},
      {"negative", good(), {"TESLA_L=-1"}, "--fleet-weights", "finite number >= 0"},
      {"nan", good(), {"TESLA_L=nan"}, "--fleet-weights", "finite number >= 0"},
      {"inf", good(), {"TESLA_L=inf"}, "--fleet-weights", "finite number >= 0"},
      {"text", good(), {"TESLA_L=much"}, "--fleet-weights", "not a number"},
      {"noeq", good(), {"TESLA_L"}, "--fleet-weights", "expected ID=WEIGHT"},
      {"twice", good(), {"TESLA_L=1", "TESLA_L=2"}, "--fleet-weights", "twice"},
      {"allzero", good(), {"TESLA_L=0", "BMW_I3_S=0"}, "--fleet-weights", "every make's weight is 0"},
      {"null", good(), {"asta_car3=1"}, "groups[2].recommended", "no usable model for group 'asta_car3'"},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    const auto [what, field] = error_of(write(c.doc, c.name + ".json"), c.weights);
    EXPECT_EQ(field, c.field) << what;
    EXPECT_NE(what.find(c.says), std::string::npos) << what;
    EXPECT_NE(what.find(c.name + ".json"), std::string::npos) << what;
  }
  // Not JSON, not an object, no file at all.
  {
    const auto f = dir_.path() / "truncated.json";
    std::ofstream(f) << good().dump().substr(0, 40);
    EXPECT_NE(error_of(f).first.find("not valid JSON"), std::string::npos);
  }
  EXPECT_NE(error_of(write(nlohmann::json::array({1, 2}), "array.json")).first.find("not a racer catalog"), std::string::npos);
  EXPECT_NE(error_of(dir_.path() / "missing.json").first.find("no such catalog file"), std::string::npos);
  // A model file that is there but broken: the model's own InputError, naming that file.
  std::ofstream(dir_.path() / "groups" / "TESLA_L" / "models" / "ovrv.json") << "{\"format\": \"racer-model\"";
  const auto c = read_fleet_catalog(write(good()));
  try {
    fleet_entries(c);
    ADD_FAILURE() << "expected an InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("TESLA_L/models/ovrv.json"), std::string::npos) << e.what();
  }
}

TEST(Fuel, ByRoleAndVehicleClassComparesLikeWithLike) {
  std::vector<TripRecord> trips(3);
  trips[0] = {"a", "acc", 0, 100, 100, 2000, 5, 0, 0, true, 150000.0, 470000.0, true};
  trips[1] = {"b", "car", 0, 100, 100, 2000, 5, 0, 0, true, 100000.0, 310000.0, true};
  trips[2] = {"c", "lorry", 0, 100, 100, 1000, 2, 0, 0, true, 300000.0, 900000.0, true};
  const std::map<std::string, std::string> em{{"acc", "HBEFA3/PC_G_EU4"}, {"car", "HBEFA3/PC_G_EU4"}, {"lorry", "HBEFA3/HDV"}};
  const auto v = vehicle_fuel(trips, em, false, [](const std::string& id) { return id == "a" ? std::string("controlled") : std::string("human"); },
                              {{"acc", "passenger"}, {"car", "passenger"}, {"lorry", "truck"}});
  ASSERT_EQ(v.size(), 3u);
  EXPECT_EQ(v[2].vclass, "truck");
  const auto j = fuel_json(v, em);
  ASSERT_TRUE(j.contains("by_role_class"));
  const auto& rc = j["by_role_class"];
  EXPECT_EQ(rc["human"]["passenger"]["vehicles"], 1);
  EXPECT_EQ(rc["human"]["truck"]["vehicles"], 1);
  EXPECT_EQ(rc["controlled"]["passenger"]["vehicles"], 1);
  EXPECT_FALSE(rc["controlled"].contains("truck"));
  EXPECT_EQ(rc["all"]["passenger"]["vehicles"], 2);
  // The humans' passenger cars alone: b's 100 g over 2 km, not the truck's litres mixed in.
  EXPECT_NEAR(rc["human"]["passenger"]["fuel_l_per_100km"].get<double>(), 100.0 / 742.0 / 0.02, 1e-9);
  EXPECT_NEAR(rc["human"]["truck"]["fuel_l_per_100km"].get<double>(), 300.0 / 836.0 / 0.01, 1e-9);
  // Without classes (the old callers): no such breakdown.
  EXPECT_FALSE(fuel_json(vehicle_fuel(trips, em, false, [](const std::string&) { return std::string("x"); }), em).contains("by_role_class"));
}

}  // namespace
}  // namespace racer::sumo
