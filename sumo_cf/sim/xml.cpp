#include "sim/xml.h"

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <sstream>

#include <zlib.h>

#include "common/error.h"

namespace racer::sumo {

std::optional<std::string> read_maybe_gzipped(const std::filesystem::path& path) {
  // zlib's gz reader passes a file that is not gzip through as it is.
  gzFile f = gzopen(path.c_str(), "rb");
  if (!f) return std::nullopt;
  std::string text;
  char buf[1 << 16];
  int n = 0;
  while ((n = gzread(f, buf, sizeof(buf))) > 0) text.append(buf, static_cast<std::size_t>(n));
  const bool ok = n == 0;
  gzclose(f);
  if (!ok) return std::nullopt;
  return text;
}

std::string plain_name(const std::filesystem::path& file) {
  std::string name = file.filename().string();
  if (name.size() > 3 && name.compare(name.size() - 3, 3, ".gz") == 0) name.resize(name.size() - 3);
  return name;
}

std::size_t line_of_offset(const std::filesystem::path& path, std::ptrdiff_t offset) {
  const auto text = read_maybe_gzipped(path);
  if (!text || offset < 0) return 0;
  const auto end = text->begin() + std::min<std::ptrdiff_t>(offset, static_cast<std::ptrdiff_t>(text->size()));
  return 1 + static_cast<std::size_t>(std::count(text->begin(), end, '\n'));
}

void load_xml(pugi::xml_document& doc, const std::filesystem::path& path, const std::string& what) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    throw InputError(path.string(), 0, "", what + " does not exist (or is not a file)");
  }
  const auto text = read_maybe_gzipped(path);
  if (!text) throw InputError(path.string(), 0, "", what + " cannot be read (or is a broken gzip file)");
  const pugi::xml_parse_result r = doc.load_buffer(text->data(), text->size(), pugi::parse_default | pugi::parse_declaration);
  if (r) return;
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
