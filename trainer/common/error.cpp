#include "common/error.h"

namespace racer {
namespace {
std::string format_location(const std::string& file, std::size_t line, const std::string& field,
                            const std::string& message) {
  // Without a file the field is a command-line option ("--epochs: must be >= 1").
  if (file.empty()) return field.empty() ? message : field + ": " + message;
  std::string out = file;
  if (line > 0) out += ":" + std::to_string(line);
  // CSV problems sit in a column; model files and checkpoints (JSON) have fields.
  const bool json = file.size() >= 5 && (file.ends_with(".json") || file.ends_with(".ckpt"));
  // ...and SUMO's XML files (networks, routes, configurations) attributes or options.
  const bool xml = file.ends_with(".xml") || file.ends_with(".sumocfg") || file.ends_with(".cfg");
  if (!field.empty()) out += (json ? ": field '" : xml ? ": '" : ": column '") + field + "'";
  out += ": " + message;
  return out;
}
}  // namespace

InputError::InputError(std::string file, std::size_t line, std::string field, const std::string& message)
    : std::runtime_error(format_location(file, line, field, message)),
      file_(std::move(file)),
      line_(line),
      field_(std::move(field)) {}

InputError::InputError(const std::string& message) : std::runtime_error(message) {}

}  // namespace racer
