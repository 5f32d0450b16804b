#include "common/json_fields.h"

#include <cmath>

#include "common/error.h"

namespace racer {

void JsonFields::fail(const std::string& key, const std::string& message) const {
  throw InputError(file, 0, path.empty() ? key : path + "." + key, message);
}

const nlohmann::json& JsonFields::object(const nlohmann::json& parent, const std::string& key) const {
  if (!parent.is_object() || !parent.contains(key)) fail(key, "missing");
  const auto& value = parent.at(key);
  if (!value.is_object()) fail(key, "must be an object");
  return value;
}

double JsonFields::number(const nlohmann::json& parent, const std::string& key) const {
  if (!parent.is_object() || !parent.contains(key)) fail(key, "missing");
  const auto& value = parent.at(key);
  if (!value.is_number()) fail(key, "must be a number");
  const double x = value.get<double>();
  if (!std::isfinite(x)) fail(key, "must be finite");
  return x;
}

long long JsonFields::integer(const nlohmann::json& parent, const std::string& key) const {
  if (!parent.is_object() || !parent.contains(key)) fail(key, "missing");
  const auto& value = parent.at(key);
  if (!value.is_number_integer()) fail(key, "must be an integer");
  return value.get<long long>();
}

std::string JsonFields::string(const nlohmann::json& parent, const std::string& key) const {
  if (!parent.is_object() || !parent.contains(key)) fail(key, "missing");
  const auto& value = parent.at(key);
  if (!value.is_string()) fail(key, "must be a string");
  return value.get<std::string>();
}

std::vector<double> JsonFields::numbers(const nlohmann::json& parent, const std::string& key) const {
  if (!parent.is_object() || !parent.contains(key)) fail(key, "missing");
  const auto& value = parent.at(key);
  if (!value.is_array()) fail(key, "must be an array of numbers");
  std::vector<double> out;
  out.reserve(value.size());
  for (std::size_t i = 0; i < value.size(); ++i) {
    if (!value[i].is_number()) fail(key + "[" + std::to_string(i) + "]", "must be a number");
    const double x = value[i].get<double>();
    if (!std::isfinite(x)) fail(key + "[" + std::to_string(i) + "]", "must be finite");
    out.push_back(x);
  }
  return out;
}

}  // namespace racer
