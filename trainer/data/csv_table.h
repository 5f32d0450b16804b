#pragma once
// A tolerant CSV tokenizer for the trajectory readers. It splits a text into rows of fields and keeps
// each row's 1-based line number in the file, so that every later rejection can point at the line a
// user opens in an editor. What it tolerates is what users' tools write: a UTF-8 BOM, CRLF or CR
// line endings, blank lines (skipped), '#' comment lines (skipped), spaces around fields and
// double-quoted fields. It knows nothing about columns or numbers' meaning: that is the readers' job.
#include <cstddef>
#include <string>
#include <string_view>
#include <vector>

namespace racer {

class CsvTable {
 public:
  // Tokenizes `text`, which must outlive the table (fields are views into it). `name` (the file
  // path) is used in errors. Throws InputError for an unterminated quoted field.
  CsvTable(std::string_view text, std::string name);

  const std::string& name() const { return name_; }
  std::size_t rows() const { return lines_.size(); }
  std::size_t line(std::size_t row) const { return lines_[row]; }  // 1-based line in the file
  std::size_t width(std::size_t row) const { return starts_[row + 1] - starts_[row]; }
  // Field `col` of `row`, without surrounding spaces or quotes (a doubled "" inside quotes stays
  // doubled: no field the readers interpret can contain a quote).
  std::string_view field(std::size_t row, std::size_t col) const { return fields_[starts_[row] + col]; }

 private:
  std::string name_;
  std::vector<std::size_t> lines_;
  std::vector<std::size_t> starts_;  // fields of row r are fields_[starts_[r] .. starts_[r+1])
  std::vector<std::string_view> fields_;
};

enum class NumberStatus { kOk, kEmpty, kNotNumber, kNotFinite, kOutOfRange };

// Parses a whole field as a decimal or scientific number (std::from_chars, locale-independent; a
// leading '+' is accepted). kEmpty also for the missing-value words NA, N/A, #N/A, null, None;
// kNotFinite for nan/inf spellings; kOutOfRange beyond double's range.
NumberStatus parse_number(std::string_view field, double& value);

}  // namespace racer
