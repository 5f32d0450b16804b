#pragma once
// The set of current states a certificate speaks about: a box in (s, v, r) (r = vl - v), and which
// histories it covers.
#include <array>
#include <string>

namespace racer {

struct StateBox {
  std::array<double, 3> lo, hi;  // order s (m), v (m/s), r (m/s)
};

// "s=2:120,v=0:40,r=-10:10": any subset of s, v, r (the rest keep `base`'s ranges), each once.
// lo == hi pins a coordinate. InputError (field "--box") on bad syntax, unknown or repeated names,
// empty, inverted or non-finite ranges.
StateBox parse_state_box(const std::string& text, const StateBox& base);
StateBox parse_state_box(const std::string& text);  // base: default_state_box()
// s 2..120 m, v 0..40 m/s, r -10..10 m/s: a box for tests and examples. certify and compare
// default to the box the runtime feeds the model instead (runtime_state_box, certify.h).
StateBox default_state_box();
std::string format_state_box(const StateBox& box);  // the parse_state_box syntax

// Which histories (the window rows before the current state) a certificate covers.
//   kAny: every history whatsoever (any real past states, physical or not, inside the box or not).
//   kBox: every history whose rows all lie in the box (s, v, r in their ranges; vl = v + r).
enum class HistoryClaim { kAny, kBox };

}  // namespace racer
