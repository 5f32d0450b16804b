#include "runtime/model_file.h"

#include <map>
#include <mutex>

#include "common/error.h"
#include "models/acc.h"
#include "models/gipps.h"
#include "models/idm.h"
#include "models/ovrv.h"
#include "runtime/net_model.h"
#include "runtime/support_blend.h"

namespace racer {
namespace {

struct Registry {
  // Every kind racer writes is registered here, next to its class; adding a model is one line.
  Registry()
      : factories{{"ovrv", &OvrvModel::from_json},
                  {"idm", &IdmModel::from_json},
                  {"gipps", &GippsModel::from_json},
                  {"acc", &AccModel::from_json},
                  {"nn", NetModel::factory("nn")},
                  {"pinn", NetModel::factory("pinn")},
                  {"racer", NetModel::factory("racer")},
                  {"racer-past", NetModel::factory("racer-past")},
                  {"racer-m", NetModel::factory("racer-m")},
                  {"racer-mi", NetModel::factory("racer-mi")},
                  {"racer-s", NetModel::factory("racer-s")},
                  {"racer-phys", NetModel::factory("racer-phys")}} {}
  std::mutex mutex;
  std::map<std::string, ModelFactory> factories;
};

Registry& registry() {
  static Registry r;
  return r;
}

}  // namespace

void register_model_kind(const std::string& kind, ModelFactory factory) {
  auto& r = registry();
  std::lock_guard<std::mutex> lock(r.mutex);
  r.factories[kind] = std::move(factory);
}

LoadedModel model_from_json(const nlohmann::json& doc, const std::string& source) {
  const JsonFields root{source, ""};
  if (!doc.is_object()) throw InputError(source, 0, "", "not a racer model file (expected a JSON object)");
  const std::string format = root.string(doc, "format");
  if (format != kModelFormat) root.fail("format", "is '" + format + "', expected '" + kModelFormat + "'");
  const long long version = root.integer(doc, "version");
  if (version != kModelFormatVersion) {
    root.fail("version", "is " + std::to_string(version) + "; this racer reads version " +
                             std::to_string(kModelFormatVersion));
  }
  const std::string kind = root.string(doc, "kind");
  ModelFactory factory;
  {
    auto& r = registry();
    std::lock_guard<std::mutex> lock(r.mutex);
    auto it = r.factories.find(kind);
    if (it == r.factories.end()) {
      std::string known;
      for (const auto& [name, unused] : r.factories) known += (known.empty() ? "" : ", ") + name;
      root.fail("kind", "unknown model kind '" + kind + "' (known: " + known + ")");
    }
    factory = it->second;
  }
  LoadedModel out;
  out.model = factory(root.object(doc, "params"), root.child("params"));
  // A learned model with its car's physics where its data ends (runtime/support_blend.h).
  if (doc.contains("blend")) {
    if (!out.model->learned()) root.fail("blend", "only a learned model can be blended with its physics, not '" + kind + "'");
    out.model = std::make_unique<SupportBlendModel>(std::move(out.model),
                                                    SupportBlend::from_json(root.object(doc, "blend"), root.child("blend")));
  }
  if (doc.contains("meta")) out.meta = doc.at("meta");
  return out;
}

LoadedModel load_model(const std::filesystem::path& path) {
  const std::string text = read_file(path);
  nlohmann::json doc = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (doc.is_discarded()) {
    throw InputError(path.string(), 0, "", "not valid JSON (corrupt or truncated model file)");
  }
  return model_from_json(doc, path.string());
}

nlohmann::json model_to_json(const CarFollowingModel& model, const nlohmann::json& meta) {
  nlohmann::json doc;
  doc["format"] = kModelFormat;
  doc["version"] = kModelFormatVersion;
  doc["kind"] = model.kind();
  doc["params"] = model.params_json();
  if (const auto* blended = dynamic_cast<const SupportBlendModel*>(&model)) doc["blend"] = blended->blend().to_json();
  doc["meta"] = meta.is_null() ? nlohmann::json::object() : meta;
  return doc;
}

void save_model(const std::filesystem::path& path, const CarFollowingModel& model, const nlohmann::json& meta,
                Overwrite overwrite) {
  write_file_atomically(path, model_to_json(model, meta).dump(1) + "\n", overwrite);
}

}  // namespace racer
