#pragma once
// The training envelope and the ONE policy for what a model is fed, and when it should not drive,
// outside it. Used by the SUMO controller (sumo_cf/control) and, as an option of
// `racer-train evaluate --envelope`, by the offline closed loop, so both feed a model the same
// states and their trajectories agree with the policy on as well.
//
// Feeding (EnvelopePolicy::feed): every window row is mapped coordinate-wise in (s, v, r):
//   s' = clamp(s, s_min, s_max),  v' = clamp(v, v_min, v_max),  r' = clamp(r, r_min, r_max),
//   vl' = v' + r'.
// Each coordinate map is non-decreasing in its own coordinate and ignores the others, so a model
// with da/dv <= 0, da/ds >= 0, da/dr >= 0 (at fixed other coordinates) keeps those signs in the
// state it is actually in. (Clamping v and vl separately, as before, does not: below v_min the fed
// r = clamp(vl) - v_min grows with v at fixed r, and a closing leader at v = 2, vl = 1 with
// v_min = 4.7 is fed r = 0.)
//
// Hand-over (EnvelopePolicy::hands_over, used by the SUMO driver layer): a clamped state is still
// a state the model never saw. Where the current state is below the shortest trained spacing (a gap
// that keeps shrinking would be hidden at s_min) or outside the trained speeds (e.g. stop-and-go
// below the slowest trained speed), the vehicle should be driven by something else. Beyond s_max
// the model is fed s_max ("far", what it saw as far; a rational model then accelerates no more than
// it would at the true gap) and r is clamped on both sides; neither hands over.
//
// Taking back (HandoverLatch): only after the current state has been inside the envelope with a
// margin (take_back_margin_v / _s) for `hold_steps` consecutive steps. The margin keeps a vehicle
// hovering at a bound from flipping every step; holding at least the model's history length means
// that when the model resumes, its whole window holds states the vehicle really lived inside the
// envelope (the history keeps being recorded while something else drives).
#include <algorithm>
#include <span>
#include <string>

#include <nlohmann/json.hpp>

#include "data/dataset.h"
#include "data/trajectory.h"
#include "models/car_following_model.h"

namespace racer {

struct Envelope {
  double s_min = 0.5, s_max = 150.0;  // m
  double v_min = 0.0, v_max = 45.0;   // m/s
  double r_min = -20.0, r_max = 20.0; // m/s, leader minus follower
  bool from_model = false;            // read from the model file (false: the wide defaults above)

  // meta["envelope"] (or meta["training"]["envelope"]) = {"s": [lo, hi], "v": [lo, hi], "r": [lo, hi]}
  // when the trainer stored one; the defaults above (wide: all of the real ACC data fits) otherwise.
  // Malformed ranges are an InputError naming `source` and the field.
  static Envelope from_meta(const nlohmann::json& meta, const std::string& source);
  nlohmann::json to_json() const;  // {"s": [lo, hi], "v": ..., "r": ..., "from_model": bool}
};

// The ranges of s, v and r over the train rows of every file of the runs a model is trained or
// calibrated on: what train and calibrate store as meta["envelope"] (plus "rows": "train").
nlohmann::json training_envelope(const Runs& runs);

// Which bounds a state lies beyond (bit flags; 0 = inside).
enum EnvelopeExit : unsigned {
  kBelowSMin = 1u << 0,
  kAboveSMax = 1u << 1,
  kBelowVMin = 1u << 2,
  kAboveVMax = 1u << 3,
  kBelowRMin = 1u << 4,
  kAboveRMax = 1u << 5,
};
unsigned envelope_exits(const Envelope& e, const CfState& x);
// "v < v_min, s < s_min" for messages and reports ("" when inside).
std::string describe_exits(unsigned exits);

struct EnvelopePolicyOptions {
  double take_back_margin_v = 0.5;  // m/s inside [v_min, v_max] (at most 10 % of that range)
  double take_back_margin_s = 1.0;  // m above s_min (at most 10 % of [s_min, s_max])
  int hold_steps = 10;              // consecutive inside steps before taking back (raised to the history length)
};

class EnvelopePolicy {
 public:
  EnvelopePolicy() = default;
  explicit EnvelopePolicy(Envelope envelope, EnvelopePolicyOptions options = {});

  const Envelope& envelope() const { return env_; }
  const EnvelopePolicyOptions& options() const { return opt_; }

  // The state the model reads for state x (see the top of this file).
  CfState feed(const CfState& x) const;
  void feed(std::span<CfState> window) const;  // every row, in place

  // The current state asks for a hand-over: s < s_min, v < v_min or v > v_max.
  static constexpr unsigned kHandOverExits = kBelowSMin | kBelowVMin | kAboveVMax;
  bool hands_over(const CfState& x) const { return (envelope_exits(env_, x) & kHandOverExits) != 0; }
  // Inside the hand-over bounds by the take-back margins.
  bool may_take_back(const CfState& x) const;
  // The gap is below where a take-back may start (s_min plus its margin): too close for the model.
  bool gap_too_short(const CfState& x) const { return x.s < env_.s_min + margin_s_; }
  // Steps to hold inside before taking back a model that reads history_length states.
  int hold_steps(int history_length) const { return std::max(opt_.hold_steps, std::max(1, history_length)); }

 private:
  Envelope env_;
  EnvelopePolicyOptions opt_;
  double margin_v_ = 0.5, margin_s_ = 1.0;
};

// Per-vehicle hysteresis of the hand-over: update() once per step with the current state says
// whether the model drives this step (true) or something else does (false).
class HandoverLatch {
 public:
  // hold: consecutive may_take_back() steps needed to take back (>= 1).
  bool update(const EnvelopePolicy& policy, const CfState& now, int hold);
  bool handed_over() const { return handed_; }
  void reset() { handed_ = false; inside_ = 0; }

 private:
  bool handed_ = false;
  int inside_ = 0;
};

}  // namespace racer
