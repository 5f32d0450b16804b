#pragma once
// A fleet of several car makes for `racer-sumo run --fleet`: a catalog (catalog.json, written by
// `racer-train catalog`) lists one trained model per real car, and each equipped vehicle of a
// penetration run becomes one make, drawn by make_draw (study/mixed.h) with the make weights.
//
// The catalog (format "racer-catalog", version 1). Only these fields are read:
//   {"format": "racer-catalog", "version": 1,
//    "groups": [{"id": ..., "car": ..., "setting": ...,
//                "recommended": {"kind": ..., "seed": ..., "file": "groups/.../model.json"} | null}]}
// `file` is relative to the folder holding the catalog; a null `recommended` is a group the catalog
// has no usable model for.
#include <filesystem>
#include <string>
#include <vector>

#include "study/scenario_run.h"

namespace racer::sumo {

struct CatalogMake {
  std::string id, car, setting;  // the group
  std::string kind;              // recommended.kind (e.g. racer-s)
  std::filesystem::path model_file;  // recommended.file, resolved against the catalog's folder
  double weight = 1.0;           // in the make draw (> 0: only makes with a weight are kept)
};

struct FleetCatalog {
  std::filesystem::path file;
  std::vector<CatalogMake> makes;  // the catalog's order, weight > 0 only
};

// Reads the catalog and applies the weights ("ID=W" each, from --fleet-weights): every group with
// a recommended model weighs 1 unless given, W = 0 leaves a make out. Throws InputError naming the
// catalog and the field for: a file that is not JSON or not a v1 catalog, a missing or mistyped
// field, two groups of one id, an id SUMO cannot take as a vType id, a recommended model file that
// does not exist; and for weights: a malformed ID=W, an id the catalog does not have, one given
// twice, a negative or non-finite weight, a weight on a group without a recommended model, or no
// make left with a weight.
FleetCatalog read_fleet_catalog(const std::filesystem::path& file, const std::vector<std::string>& weights = {});

// The weight specs of --fleet-weights as given: "ID=W,ID2=W2" (comma-separated, repeatable).
std::vector<std::string> split_weight_specs(const std::vector<std::string>& args);

// One fleet entry per make (its model file loaded, load_fleet_entry), each a penetration target
// vType named after the make's id: what run_scenario switches the equipped vehicles to.
std::vector<FleetEntry> fleet_entries(const FleetCatalog& catalog);

}  // namespace racer::sumo
