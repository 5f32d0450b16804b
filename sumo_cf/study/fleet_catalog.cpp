#include "study/fleet_catalog.h"

#include <cmath>
#include <cstdlib>
#include <map>
#include <set>

#include <nlohmann/json.hpp>

#include "common/atomic_file.h"
#include "common/error.h"
#include "common/json_fields.h"
#include "sim/user_scenario.h"

namespace racer::sumo {
namespace {

constexpr const char* kCatalogFormat = "racer-catalog";
constexpr long long kCatalogVersion = 1;

// A weight as given: a plain decimal number (strtod, all of it), finite and >= 0.
double parse_weight(const std::string& catalog, const std::string& spec, const std::string& text) {
  char* end = nullptr;
  const double w = text.empty() ? NAN : std::strtod(text.c_str(), &end);
  if (text.empty() || end != text.c_str() + text.size()) {
    throw InputError(catalog, 0, "--fleet-weights", "'" + spec + "': the weight is not a number");
  }
  if (!std::isfinite(w) || w < 0.0) {
    throw InputError(catalog, 0, "--fleet-weights", "'" + spec + "': a weight must be a finite number >= 0");
  }
  return w;
}

}  // namespace

std::vector<std::string> split_weight_specs(const std::vector<std::string>& args) {
  std::vector<std::string> out;
  for (const auto& a : args) {
    std::size_t from = 0;
    for (;;) {
      const std::size_t comma = a.find(',', from);
      out.push_back(a.substr(from, comma == std::string::npos ? std::string::npos : comma - from));
      if (comma == std::string::npos) break;
      from = comma + 1;
    }
  }
  return out;
}

FleetCatalog read_fleet_catalog(const std::filesystem::path& file, const std::vector<std::string>& weights) {
  const std::string name = file.string();
  if (!std::filesystem::is_regular_file(file)) throw InputError(name, 0, "", "--fleet: no such catalog file");
  const nlohmann::json doc = nlohmann::json::parse(read_file(file), nullptr, /*allow_exceptions=*/false);
  if (doc.is_discarded()) throw InputError(name, 0, "", "not valid JSON (a catalog.json of racer-train catalog expected)");
  if (!doc.is_object()) throw InputError(name, 0, "", "not a racer catalog (expected a JSON object)");
  const JsonFields root{name, ""};
  const std::string format = root.string(doc, "format");
  if (format != kCatalogFormat) root.fail("format", "is '" + format + "', expected '" + kCatalogFormat + "'");
  const long long version = root.integer(doc, "version");
  if (version != kCatalogVersion) {
    root.fail("version", "is " + std::to_string(version) + "; this racer reads version " + std::to_string(kCatalogVersion));
  }
  if (!doc.contains("groups")) root.fail("groups", "missing");
  if (!doc.at("groups").is_array()) root.fail("groups", "must be an array");
  const auto& groups = doc.at("groups");

  // Every group, with or without a model: a weight may name any of them (and is refused on one without).
  struct Group {
    CatalogMake make;
    bool has_model = false;
    std::string field;  // groups[i], for messages
  };
  std::vector<Group> all;
  std::map<std::string, std::size_t> index;
  const std::filesystem::path folder = file.parent_path();
  for (std::size_t i = 0; i < groups.size(); ++i) {
    const JsonFields g = root.child("groups[" + std::to_string(i) + "]");
    const auto& gj = groups[i];
    if (!gj.is_object()) root.fail("groups[" + std::to_string(i) + "]", "must be an object");
    Group group;
    group.field = g.path;
    group.make.id = g.string(gj, "id");
    group.make.car = g.string(gj, "car");
    group.make.setting = g.string(gj, "setting");
    // The id becomes the make's vType id in SUMO.
    if (!is_valid_sumo_id(group.make.id)) {
      g.fail("id", "'" + group.make.id + "' is not a valid SUMO vType id (no spaces, nor any of | \\ ' \" ; , < > &)");
    }
    if (!index.emplace(group.make.id, all.size()).second) g.fail("id", "'" + group.make.id + "' is the id of an earlier group too");
    if (!gj.contains("recommended")) g.fail("recommended", "missing (null for a group without a usable model)");
    const auto& rec = gj.at("recommended");
    if (!rec.is_null()) {
      const JsonFields r = g.child("recommended");
      if (!rec.is_object()) g.fail("recommended", "must be an object or null");
      group.make.kind = r.string(rec, "kind");
      const std::string rel = r.string(rec, "file");
      if (rel.empty()) r.fail("file", "is empty");
      group.make.model_file = folder / rel;
      group.has_model = true;
    }
    all.push_back(std::move(group));
  }

  // The weights: 1 for every group with a model unless given.
  std::vector<double> w(all.size());
  for (std::size_t i = 0; i < all.size(); ++i) w[i] = all[i].has_model ? 1.0 : 0.0;
  std::set<std::string> given;
  for (const auto& spec : weights) {
    const auto eq = spec.find('=');
    if (eq == std::string::npos || eq == 0) throw InputError(name, 0, "--fleet-weights", "'" + spec + "': expected ID=WEIGHT");
    const std::string id = spec.substr(0, eq);
    const auto it = index.find(id);
    if (it == index.end()) {
      std::string ids;
      for (const auto& g : all) ids += (ids.empty() ? "" : ", ") + g.make.id;
      throw InputError(name, 0, "--fleet-weights", "'" + spec + "': the catalog has no group '" + id + "' (groups: " + ids + ")");
    }
    if (!given.insert(id).second) throw InputError(name, 0, "--fleet-weights", "'" + id + "' is given a weight twice");
    const double x = parse_weight(name, spec, spec.substr(eq + 1));
    if (x > 0.0 && !all[it->second].has_model) {
      throw InputError(name, 0, all[it->second].field + ".recommended",
                       "is null: the catalog has no usable model for group '" + id + "', so --fleet-weights cannot weigh it");
    }
    w[it->second] = x;
  }

  FleetCatalog out;
  out.file = file;
  for (std::size_t i = 0; i < all.size(); ++i) {
    if (!(w[i] > 0.0)) continue;
    const Group& g = all[i];
    if (!std::filesystem::is_regular_file(g.make.model_file)) {
      throw InputError(name, 0, g.field + ".recommended.file", "no such model file: " + g.make.model_file.string());
    }
    out.makes.push_back(g.make);
    out.makes.back().weight = w[i];
  }
  if (out.makes.empty()) {
    throw InputError(name, 0, weights.empty() ? "groups" : "--fleet-weights",
                     weights.empty() ? "no group has a recommended model: the fleet would have no make"
                                     : "every make's weight is 0: the fleet would have no make");
  }
  return out;
}

std::vector<FleetEntry> fleet_entries(const FleetCatalog& catalog) {
  std::vector<FleetEntry> out;
  out.reserve(catalog.makes.size());
  for (const auto& m : catalog.makes) {
    FleetEntry e = load_fleet_entry(m.id, m.model_file);
    e.make = m.id;
    e.car = m.car;
    e.setting = m.setting;
    e.weight = m.weight;
    out.push_back(std::move(e));
  }
  return out;
}

}  // namespace racer::sumo
