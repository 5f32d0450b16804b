#pragma once
// The training envelope: the ranges of spacing, speed and relative speed the model saw in training.
// A learned model is only trustworthy inside them, so every input is clamped into the envelope
// before inference (a vehicle 400 m behind its leader is fed s = s_max, which is what "far" meant in
// training). Clamping is applied to model inputs only; SUMO's state is never altered.
#include <nlohmann/json.hpp>

#include "models/car_following_model.h"

namespace racer::sumo {

struct Envelope {
  double s_min = 0.5, s_max = 150.0;  // m
  double v_min = 0.0, v_max = 45.0;   // m/s
  double r_min = -20.0, r_max = 20.0; // m/s, leader minus follower

  // meta["envelope"] (or meta["training"]["envelope"]) = {"s": [lo, hi], "v": [lo, hi], "r": [lo, hi]}
  // when the trainer stored one; the defaults above (wide: all of the real ACC data fits) otherwise.
  // Malformed ranges are an InputError naming `source`.
  static Envelope from_meta(const nlohmann::json& meta, const std::string& source);

  // v and vl clamped to [v_min, v_max], then vl moved so that r is within [r_min, r_max].
  CfState clamp(const CfState& x) const;
  nlohmann::json to_json() const;
};

}  // namespace racer::sumo
