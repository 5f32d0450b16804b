#pragma once
// Checked access to JSON fields for loaders: a missing or mistyped field becomes an InputError that
// names the file and the field's path (e.g. "params.k1"), never an nlohmann exception or a crash.
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace racer {

struct JsonFields {
  std::string file;  // for messages
  std::string path;  // dotted path of the object being read, "" at the root

  const nlohmann::json& object(const nlohmann::json& parent, const std::string& key) const;
  double number(const nlohmann::json& parent, const std::string& key) const;  // finite only
  long long integer(const nlohmann::json& parent, const std::string& key) const;
  std::string string(const nlohmann::json& parent, const std::string& key) const;
  std::vector<double> numbers(const nlohmann::json& parent, const std::string& key) const;  // finite
  JsonFields child(const std::string& key) const { return {file, path.empty() ? key : path + "." + key}; }
  [[noreturn]] void fail(const std::string& key, const std::string& message) const;
};

}  // namespace racer
