#include "control/envelope.h"

#include <algorithm>
#include <cmath>

#include "common/error.h"

namespace racer::sumo {
namespace {

void read_range(const nlohmann::json& env, const char* key, double& lo, double& hi, const std::string& source,
                const std::string& path) {
  if (!env.contains(key)) return;
  const auto& r = env.at(key);
  if (!r.is_array() || r.size() != 2 || !r[0].is_number() || !r[1].is_number()) {
    throw InputError(source, 0, path + "." + key, "expected [low, high] (two numbers)");
  }
  const double a = r[0].get<double>(), b = r[1].get<double>();
  if (!std::isfinite(a) || !std::isfinite(b) || !(a < b)) {
    throw InputError(source, 0, path + "." + key, "expected finite numbers with low < high");
  }
  lo = a;
  hi = b;
}

}  // namespace

Envelope Envelope::from_meta(const nlohmann::json& meta, const std::string& source) {
  Envelope e;
  if (!meta.is_object()) return e;
  const nlohmann::json* env = nullptr;
  std::string path;
  if (meta.contains("envelope")) {
    env = &meta.at("envelope");
    path = "meta.envelope";
  } else if (meta.contains("training") && meta.at("training").is_object() && meta.at("training").contains("envelope")) {
    env = &meta.at("training").at("envelope");
    path = "meta.training.envelope";
  }
  if (env == nullptr) return e;
  if (!env->is_object()) throw InputError(source, 0, path, "expected an object with s, v, r ranges");
  read_range(*env, "s", e.s_min, e.s_max, source, path);
  read_range(*env, "v", e.v_min, e.v_max, source, path);
  read_range(*env, "r", e.r_min, e.r_max, source, path);
  return e;
}

CfState Envelope::clamp(const CfState& x) const {
  CfState c;
  c.s = std::clamp(x.s, s_min, s_max);
  c.v = std::clamp(x.v, v_min, v_max);
  const double vl = std::clamp(x.vl, v_min, v_max);
  c.vl = c.v + std::clamp(vl - c.v, r_min, r_max);
  return c;
}

nlohmann::json Envelope::to_json() const {
  return {{"s", {s_min, s_max}}, {"v", {v_min, v_max}}, {"r", {r_min, r_max}}};
}

}  // namespace racer::sumo
