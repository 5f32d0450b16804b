#pragma once
// Every XML file racer reads or writes goes through pugixml: attribute values are escaped on the
// way out and unescaped on the way in, so ids and paths with '&', '<', '"' or spaces survive, and a
// file that is not well-formed XML is an InputError naming the file and the line.
#include <filesystem>
#include <optional>
#include <string>

#include <pugixml.hpp>

#include "common/atomic_file.h"

namespace racer::sumo {

// Parses `path` (plain or gzip-compressed); InputError(path, line, "", "<what> is not well-formed XML: ...") on a parse error,
// InputError(path, 0, ...) when it cannot be read.
void load_xml(pugi::xml_document& doc, const std::filesystem::path& path, const std::string& what);

// The document as text (UTF-8, two-space indent, with an XML declaration).
std::string xml_text(const pugi::xml_document& doc);

// Writes the document atomically (common/atomic_file.h).
void save_xml(const pugi::xml_document& doc, const std::filesystem::path& path, Overwrite overwrite = Overwrite::kYes);

// A number as SUMO reads it: up to 10 significant digits, no locale.
std::string xml_number(double x);

// Sets attribute `name` of `node` (creating it when absent).
void set_attr(pugi::xml_node node, const char* name, const std::string& value);
void set_attr(pugi::xml_node node, const char* name, double value);

// The 1-based line of byte `offset` in `path`'s (decompressed) text (0 if unreadable).
std::size_t line_of_offset(const std::filesystem::path& path, std::ptrdiff_t offset);

// A file's bytes, gunzipped when it is gzip-compressed (by its content, as SUMO reads it, whatever
// its name); nullopt when it cannot be read or is a broken gzip stream.
std::optional<std::string> read_maybe_gzipped(const std::filesystem::path& path);

// `file`'s name without a trailing ".gz" (the name of racer's plain-text copy of it).
std::string plain_name(const std::filesystem::path& file);

}  // namespace racer::sumo
