// The pair-format CSV writer (the readers' counterpart, declared in readers.h).
#include <charconv>
#include <cmath>
#include <string>
#include <stdexcept>
#include <string_view>
#include <system_error>

#include "common/error.h"
#include "data/readers.h"

namespace racer {
namespace {

// Fixed notation with 6 decimals (so reading back is within 5e-7 of the value), trailing zeros
// dropped so times read "0.1" and not "0.100000". std::to_chars ignores the C locale, so a
// decimal comma can never appear.
void append_number(std::string& out, double x) {
  char buf[400];  // enough for any finite double in fixed notation with 6 decimals
  const auto res = std::to_chars(buf, buf + sizeof buf, x, std::chars_format::fixed, 6);
  if (res.ec != std::errc()) throw std::logic_error("format_pair_csv: number does not fit the buffer");
  const char* end = res.ptr;
  while (end[-1] == '0') --end;
  if (end[-1] == '.') --end;
  std::string_view text(buf, static_cast<std::size_t>(end - buf));
  if (text == "-0") text = "0";  // a value in (-5e-7, 0) rounds to zero; no signed zero in files
  out.append(text);
}

}  // namespace

std::string format_pair_csv(const Trajectory& tr) {
  const std::string file = tr.source.empty() ? std::string("trajectory") : tr.source;
  const std::size_t n = tr.t.size();
  if (tr.vl.size() != n || tr.v.size() != n || tr.s.size() != n) {
    throw InputError(file, 0, "", "columns differ in length (time " + std::to_string(n) + ", lead speed " +
                                      std::to_string(tr.vl.size()) + ", follower speed " +
                                      std::to_string(tr.v.size()) + ", spacing " + std::to_string(tr.s.size()) +
                                      "); cannot write a CSV");
  }
  static const char* const kColumns[] = {"time_s", "lead_speed_mps", "follower_speed_mps", "spacing_m"};
  std::string out = "time_s,lead_speed_mps,follower_speed_mps,spacing_m\n";
  out.reserve(out.size() + n * 44);
  for (std::size_t k = 0; k < n; ++k) {
    const double row[4] = {tr.t[k], tr.vl[k], tr.v[k], tr.s[k]};
    for (int c = 0; c < 4; ++c) {
      // The readers reject NaN/inf, so a file holding them would be unreadable: refuse to write it.
      // The line is the one the value would have had in the file (the header is line 1).
      if (!std::isfinite(row[c])) throw InputError(file, k + 2, kColumns[c], "value is not finite; cannot write it");
      if (c > 0) out.push_back(',');
      append_number(out, row[c]);
    }
    out.push_back('\n');
  }
  return out;
}

}  // namespace racer
