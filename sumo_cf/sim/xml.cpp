#include "sim/xml.h"

#include <cstdio>
#include <fstream>
#include <sstream>

#include "common/error.h"

namespace racer::sumo {

std::size_t line_of_offset(const std::filesystem::path& path, std::ptrdiff_t offset) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return 0;
  std::size_t line = 1;
  char c = 0;
  for (std::ptrdiff_t i = 0; i < offset && in.get(c); ++i) {
    if (c == '\n') ++line;
  }
  return line;
}

void load_xml(pugi::xml_document& doc, const std::filesystem::path& path, const std::string& what) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    throw InputError(path.string(), 0, "", what + " does not exist (or is not a file)");
  }
  const pugi::xml_parse_result r = doc.load_file(path.c_str(), pugi::parse_default | pugi::parse_declaration);
  if (r) return;
  if (r.status == pugi::status_file_not_found || r.status == pugi::status_io_error) {
    throw InputError(path.string(), 0, "", what + " cannot be read: " + r.description());
  }
  throw InputError(path.string(), line_of_offset(path, r.offset), "",
                   what + " is not well-formed XML: " + std::string(r.description()));
}

std::string xml_text(const pugi::xml_document& doc) {
  std::ostringstream os;
  // pugixml writes <?xml version="1.0"?> first unless the document has a declaration of its own.
  doc.save(os, "  ", pugi::format_default, pugi::encoding_utf8);
  return os.str();
}

void save_xml(const pugi::xml_document& doc, const std::filesystem::path& path, Overwrite overwrite) {
  write_file_atomically(path, xml_text(doc), overwrite);
}

std::string xml_number(double x) {
  char buf[40];
  std::snprintf(buf, sizeof(buf), "%.10g", x);
  return buf;
}

void set_attr(pugi::xml_node node, const char* name, const std::string& value) {
  pugi::xml_attribute a = node.attribute(name);
  if (!a) a = node.append_attribute(name);
  a.set_value(value.c_str());
}

void set_attr(pugi::xml_node node, const char* name, double value) { set_attr(node, name, xml_number(value)); }

}  // namespace racer::sumo
