#include "data/csv_table.h"

#include <cctype>
#include <charconv>
#include <cmath>
#include <system_error>

#include "common/error.h"

namespace racer {
namespace {

bool is_blank(char c) { return c == ' ' || c == '\t'; }

std::string_view trim(std::string_view s) {
  while (!s.empty() && is_blank(s.front())) s.remove_prefix(1);
  while (!s.empty() && is_blank(s.back())) s.remove_suffix(1);
  return s;
}

bool iequals(std::string_view a, std::string_view b) {
  if (a.size() != b.size()) return false;
  for (std::size_t i = 0; i < a.size(); ++i) {
    if (std::tolower(static_cast<unsigned char>(a[i])) != std::tolower(static_cast<unsigned char>(b[i]))) return false;
  }
  return true;
}

}  // namespace

CsvTable::CsvTable(std::string_view text, std::string name) : name_(std::move(name)) {
  // Excel and Windows editors prefix UTF-8 files with a byte order mark; it is not part of the
  // first column's name.
  if (text.substr(0, 3) == "\xEF\xBB\xBF") text.remove_prefix(3);
  starts_.push_back(0);
  // Most rows of one file have the same width: reserving from the first line avoids regrowth.
  fields_.reserve(text.size() / 8 + 16);

  std::size_t pos = 0;
  std::size_t line = 0;
  const std::size_t n = text.size();
  while (pos < n) {
    ++line;
    std::size_t end = pos;
    while (end < n && text[end] != '\n' && text[end] != '\r') ++end;
    const std::string_view ln = text.substr(pos, end - pos);
    pos = end;
    if (pos < n) pos += (text[pos] == '\r' && pos + 1 < n && text[pos + 1] == '\n') ? 2 : 1;

    std::size_t i = 0;
    const std::size_t sz = ln.size();
    while (i < sz && is_blank(ln[i])) ++i;
    if (i == sz || ln[i] == '#') continue;  // blank or comment line

    while (true) {
      while (i < sz && is_blank(ln[i])) ++i;
      if (i < sz && ln[i] == '"') {
        std::size_t j = i + 1;
        while (true) {
          if (j >= sz) {
            // Quoted fields spanning lines are not supported: none of our formats has text fields,
            // so an open quote at the end of a line is a damaged file.
            throw InputError(name_, line, "", "unterminated quoted field (no closing '\"' on this line)");
          }
          if (ln[j] == '"') {
            if (j + 1 < sz && ln[j + 1] == '"') {
              j += 2;
              continue;
            }
            break;
          }
          ++j;
        }
        fields_.push_back(ln.substr(i + 1, j - i - 1));
        i = j + 1;
        while (i < sz && is_blank(ln[i])) ++i;
        if (i < sz && ln[i] != ',') {
          throw InputError(name_, line, "", "unexpected text after a closing quote in field " +
                                                std::to_string(fields_.size() - starts_.back()));
        }
      } else {
        std::size_t j = ln.find(',', i);
        if (j == std::string_view::npos) j = sz;
        fields_.push_back(trim(ln.substr(i, j - i)));
        i = j;
      }
      if (i >= sz) break;
      ++i;  // past the comma; a trailing comma yields one more (empty) field on the next pass
    }
    lines_.push_back(line);
    starts_.push_back(fields_.size());
  }
}

NumberStatus parse_number(std::string_view field, double& value) {
  if (field.empty()) return NumberStatus::kEmpty;
  std::string_view digits = field;
  // std::from_chars rejects a leading '+', which spreadsheet exports sometimes write.
  if (digits.size() > 1 && digits.front() == '+' && digits[1] != '-' && digits[1] != '+') digits.remove_prefix(1);
  const char* first = digits.data();
  const char* last = digits.data() + digits.size();
  const auto [ptr, ec] = std::from_chars(first, last, value, std::chars_format::general);
  if (ec == std::errc::result_out_of_range) return NumberStatus::kOutOfRange;
  if (ec == std::errc() && ptr == last) return std::isfinite(value) ? NumberStatus::kOk : NumberStatus::kNotFinite;
  // Spellings other tools use for missing or infinite values, so the message can say what it is.
  std::string_view word = digits;
  if (!word.empty() && (word.front() == '-' || word.front() == '+')) word.remove_prefix(1);
  for (std::string_view nonfinite : {"nan", "inf", "infinity"}) {
    if (iequals(word, nonfinite)) return NumberStatus::kNotFinite;
  }
  for (std::string_view missing : {"na", "n/a", "#n/a", "null", "none"}) {
    if (iequals(digits, missing)) return NumberStatus::kEmpty;
  }
  return NumberStatus::kNotNumber;
}

}  // namespace racer
