#include "certify/state_box.h"

#include <cmath>
#include <cstdio>
#include <sstream>

#include "common/error.h"

namespace racer {
namespace {

[[noreturn]] void bad(const std::string& text, const std::string& why) {
  throw InputError("", 0, "--box", "'" + text + "': " + why + " (expected e.g. s=2:120,v=0:40,r=-10:10)");
}

double number(const std::string& text, const std::string& part, const std::string& what) {
  if (part.empty()) bad(text, what + " is empty");
  std::size_t used = 0;
  double x = 0;
  try {
    x = std::stod(part, &used);
  } catch (const std::exception&) {
    bad(text, what + " '" + part + "' is not a number");
  }
  if (used != part.size()) bad(text, what + " '" + part + "' is not a number");
  if (!std::isfinite(x)) bad(text, what + " '" + part + "' is not finite");
  return x;
}

}  // namespace

StateBox default_state_box() { return {{2.0, 0.0, -10.0}, {120.0, 40.0, 10.0}}; }

StateBox parse_state_box(const std::string& text) { return parse_state_box(text, default_state_box()); }

StateBox parse_state_box(const std::string& text, const StateBox& base) {
  StateBox box = base;
  if (text.empty()) bad(text, "empty box");
  bool seen[3] = {false, false, false};
  std::stringstream in(text);
  std::string item;
  while (std::getline(in, item, ',')) {
    const auto eq = item.find('=');
    if (eq == std::string::npos) bad(text, "'" + item + "' is not name=lo:hi");
    const std::string name = item.substr(0, eq), range = item.substr(eq + 1);
    int k = -1;
    if (name == "s") k = 0;
    if (name == "v") k = 1;
    if (name == "r") k = 2;
    if (k < 0) bad(text, "unknown coordinate '" + name + "' (s, v or r)");
    if (seen[k]) bad(text, "'" + name + "' given twice");
    seen[k] = true;
    const auto colon = range.find(':');
    if (colon == std::string::npos) bad(text, "range of '" + name + "' is not lo:hi");
    const double lo = number(text, range.substr(0, colon), name + " lower bound");
    const double hi = number(text, range.substr(colon + 1), name + " upper bound");
    if (lo > hi) bad(text, "range of '" + name + "' is inverted (" + range + ")");
    box.lo[static_cast<std::size_t>(k)] = lo;
    box.hi[static_cast<std::size_t>(k)] = hi;
  }
  // getline drops a trailing empty item, so "s=1:2," would pass silently without this.
  if (text.back() == ',') bad(text, "empty item after ','");
  return box;
}

std::string format_state_box(const StateBox& box) {
  const char* names[3] = {"s", "v", "r"};
  std::string out;
  for (std::size_t k = 0; k < 3; ++k) {
    char buf[96];
    std::snprintf(buf, sizeof buf, "%s%s=%.17g:%.17g", k == 0 ? "" : ",", names[k], box.lo[k], box.hi[k]);
    out += buf;
  }
  return out;
}

}  // namespace racer
