#pragma once
// The model file: one self-describing, versioned JSON document for every model racer writes.
//   {"format": "racer-model", "version": 1, "kind": "<registered kind>",
//    "params": {...model-specific...},
//    "meta": {"created_by": ..., "data": {"source", "fingerprint", "rows"}, "training": {...},
//             "metrics": {...}}}
// The offline evaluator and the SUMO controller load models only through load_model(), so a model
// behaves the same in both.
#include <filesystem>
#include <functional>
#include <memory>
#include <string>

#include <nlohmann/json.hpp>

#include "common/atomic_file.h"
#include "common/json_fields.h"
#include "models/car_following_model.h"

namespace racer {

inline constexpr const char* kModelFormat = "racer-model";
inline constexpr int kModelFormatVersion = 1;

struct LoadedModel {
  std::unique_ptr<CarFollowingModel> model;
  nlohmann::json meta;  // whatever the writer stored; may be empty
};

// A factory builds a model of one kind from its "params" object, validating every field
// (errors go through `fields`, which knows the file and the path).
using ModelFactory =
    std::function<std::unique_ptr<CarFollowingModel>(const nlohmann::json& params, const JsonFields& fields)>;

// Registers a kind; later registrations of the same kind replace earlier ones.
void register_model_kind(const std::string& kind, ModelFactory factory);

// Parses and validates a document (source names it in errors).
LoadedModel model_from_json(const nlohmann::json& doc, const std::string& source);
LoadedModel load_model(const std::filesystem::path& path);

nlohmann::json model_to_json(const CarFollowingModel& model, const nlohmann::json& meta);
void save_model(const std::filesystem::path& path, const CarFollowingModel& model,
                const nlohmann::json& meta, Overwrite overwrite);

}  // namespace racer
