#pragma once
// Interval enclosures of racer-phys's head (models/physics_head.h) over a box of current states:
// from the network's enclosures of its output c and of dc (net_bounds.h), the enclosures of a and
// da_x for both derivative sets. On the ACC law a = clamp(min(a_gap + B tanh(c / B), a_speed,
// a_brake)), whose slope is the hull of the slopes of the pieces that can act on the box (the gap
// piece's: g_x + sech^2(c / B) dc_x). On OVRV
//   a    = a_ovrv + B e tanh(c / B)
//   da_x = g_x + e sech^2(c / B) dc_x + B tanh(c / B) de_x.
// Sound with rounding (interval.h), including the kinks (a slope over a box is the hull of the
// slopes of every piece the box touches).
#include "certify/interval.h"
#include "certify/net_bounds.h"
#include "certify/state_box.h"
#include "models/physics_head.h"

namespace racer {

// Replaces the network's bounds in `b` by the head's, for the box `box` of current states.
void bound_physics_head(const PhysicsHead& head, const StateBox& box, NetDerivativeBounds& b);

// The gate e_x and its slope de_x/dx of one coordinate over [x.lo, x.hi] (for tests).
iv::Interval gate_bounds(iv::Interval x, double lo, double hi, double w);
iv::Interval gate_slope_bounds(iv::Interval x, double lo, double hi, double w);

}  // namespace racer
