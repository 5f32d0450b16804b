#pragma once
// Where the data is, the learned model drives; where it ends, the car's own calibrated ACC law does.
//
// The training SUPPORT is a joint region of states, not a box per coordinate: the occupied cells of
// a grid over (v, z), where z = a_gap(s, v, r) is the car's ACC gap law (models/acc.h) at the state,
// i.e. the acceleration its physics would command there. A cell counts when at least min_count
// training rows fell into it. z merges s and r the way the car's own physics weighs them, so a
// model whose only 3 m gaps were at standstill has no support at (s = 3 m, v = 30 m/s): the law
// commands about -10 m/s^2 there, and no training row of any speed was near that. (A box per
// coordinate counts that state as seen.)
//
// The gate e(v, z) in [0, 1] is 1 on the occupied cells and falls off with the weighted Chebyshev
// distance to the nearest one, d = max(|dv| / w_v, |dz| / w_z): e = max(0, 1 - d), sampled on the
// grid's nodes and interpolated bilinearly, so that |de/dv| <= 1 / w_v and |de/dz| <= 1 / w_z
// everywhere (checked on the node differences when a file is loaded).
//
// The blended command, with L the learned model's acceleration (its window clamped into its
// training envelope box, eval/envelope.h, which keeps its signs) and x the TRUE state:
//   a = arbitrate(clamp(L, z - B e, z + B e))       z = a_gap(x), e = e(v, z(x))
//   arbitrate(c) = clamp(min(k_set (v_set - v), c, a_brake(s, r), a_safe(s, v, r)), -b_max, a_max)  (the law's own)
// Inside the support the learned model drives within a band of +-B of the car's physics; the band
// closes continuously as the state leaves the support, and beyond the ramps the command IS the
// car's ACC law. The car's set-speed control and limits bound it everywhere.
//
// Why it stays rational (for any history, whenever L is: certify proves L over its envelope box,
// which every state is clamped into). clamp(L, lo, hi) and arbitrate are non-decreasing in every
// argument, so it suffices that the band's edges hi, lo = z +- B e(v, z) have the RDC signs:
//   d(hi)/ds = z_s (1 + B e_z) >= 0        when B |e_z| <= 1          (z_s >= k_s > 0)
//   d(hi)/dr = z_r (1 + B e_z) >= 0        likewise                    (z_r >= k_v > 0)
//   d(hi)/dv = z_v (1 + B e_z) + B e_v <= 0 when B |e_z| <= 1/2 and B |e_v| <= T k_s / 2
//                                           (z_v <= -T k_s < 0)
// and the same for lo. The ramps are built as w_z = 2 B and w_v = 2 B / (T k_s), and a file whose
// gate is steeper than that is refused.
//
// The learned part is fed its state clamped into its envelope, and a rational model fed a clamped
// state is BOLDER than at the true one where the clamp moves the state the safe way: above v_max it
// reads a lower speed, below s_min a longer gap, below r_min a slower closing: a racer-s trained
// below a motorway's speeds was bounded by SUMO's safe speed on most of its steps there, its ACC law
// alone on few (docs/results.md, "Plausible cars"). So the band's upper edge also closes there,
// over kClampRamp:
//   hi = z + B e b(x),  b = o(v - v_max) o(s_min - s) o(r_min - r),  o(d) = clamp(1 - d / kClampRamp, 0, 1)
// (d taken as 0 inside). b is non-increasing in v and non-decreasing in s and r, so its own term in
// d(hi)/dx, B e db/dx, has the constraint's sign whatever its slope, and b <= 1 keeps the bounds
// above. Beyond those edges the learned model may still brake harder than the law, never less.
#include <array>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "common/json_fields.h"
#include "eval/envelope.h"
#include "models/acc.h"
#include "models/car_following_model.h"

namespace racer {

struct SupportGridSpec {
  double v_lo = 0.0, v_hi = 50.0, v_step = 1.0;     // m/s
  double z_lo = -12.0, z_hi = 12.0, z_step = 0.25;  // m/s^2 (the gap law's command)
  int min_count = 10;                               // rows (1 s at 10 Hz) for a cell to count
};

class SupportGrid {
 public:
  SupportGrid() = default;
  // The grid of the samples (v_i, z_i) (one per training row) with ramps w_v, w_z.
  static SupportGrid from_samples(const SupportGridSpec& spec, std::span<const double> v, std::span<const double> z,
                                  double ramp_v, double ramp_z);
  // {"v": [lo, hi, step], "z": [lo, hi, step], "min_count", "ramp_v", "ramp_z", "cells": [[iv, iz_first, iz_last], ...]}
  static SupportGrid from_json(const nlohmann::json& j, const JsonFields& f);
  nlohmann::json to_json() const;

  double gate(double v, double z) const;  // e in [0, 1]
  bool occupied(double v, double z) const;
  std::size_t occupied_cells() const { return occupied_count_; }
  // The steepest the interpolated gate gets: max |de/dv|, max |de/dz| (from the node differences).
  std::array<double, 2> max_slopes() const;
  double ramp_v() const { return ramp_v_; }
  double ramp_z() const { return ramp_z_; }
  const SupportGridSpec& spec() const { return spec_; }

 private:
  void build_gate();
  int nv() const;
  int nz() const;
  SupportGridSpec spec_;
  double ramp_v_ = 1.0, ramp_z_ = 1.0;
  std::vector<std::uint8_t> occupied_;  // nv x nz cells, row-major in v
  std::size_t occupied_count_ = 0;
  std::vector<double> node_gate_;       // (nv + 1) x (nz + 1) nodes
};

struct SupportBlend {
  AccParams physics;    // the car's ACC law, calibrated on the same runs
  double band = 1.0;    // B, m/s^2: how far the learned model may move from the gap law
  SupportGrid support;
  Envelope envelope;    // the box the learned part's inputs are clamped into (its training ranges)

  // The ramps the guarantee allows for this physics and band (see the top of this file).
  static std::array<double, 2> ramps(const AccParams& physics, double band);
  // The command for the learned acceleration L at the true current state x.
  double command(double learned, const CfState& x) const;
  // b(x) of the band's upper edge: 1 inside the envelope's bold-side bounds, 0 beyond them.
  double bolder_factor(const CfState& x) const;
  static constexpr double kClampRamp = 1.0;  // m/s for v and r, m for s
  double gate(const CfState& x) const;  // e at x
  nlohmann::json to_json() const;
  // Validates the physics, the band, the envelope and that the gate is no steeper than the ramps
  // the guarantee allows, naming the field that is wrong.
  static SupportBlend from_json(const nlohmann::json& j, const JsonFields& f);
};

// A learned model with its car's physics where its data ends (the file's "blend" block). Its kind,
// history, recurrence and parameters are the learned model's; it is defined everywhere.
class SupportBlendModel final : public CarFollowingModel {
 public:
  SupportBlendModel(std::unique_ptr<CarFollowingModel> learned, SupportBlend blend);

  std::string kind() const override { return learned_->kind(); }
  int history_length() const override { return learned_->history_length(); }
  bool defined_everywhere() const override { return true; }
  bool learned() const override { return true; }
  double acceleration(std::span<const CfState> history) const override;
  void acceleration_batch(std::span<const CfState> histories, std::span<double> out) const override;
  void learned_shares(std::span<const CfState> current, std::span<double> out) const override;
  std::size_t recurrent_size() const override { return learned_->recurrent_size(); }
  void start_states(std::span<const CfState> windows, std::span<double* const> states) const override;
  void step_accelerations(std::span<const CfState> current, std::span<const double* const> states,
                          std::span<double> out) const override;
  void advance_states(std::span<const CfState> current, std::span<double* const> states) const override;
  void set_threads(int threads) override { learned_->set_threads(threads); }
  nlohmann::json params_json() const override { return learned_->params_json(); }
  std::unique_ptr<CarFollowingModel> clone() const override;

  const CarFollowingModel& learned_model() const { return *learned_; }
  const SupportBlend& blend() const { return blend_; }

 private:
  // The learned part's inputs: the rows clamped into the envelope (into thread-local scratch).
  std::span<const CfState> fed(std::span<const CfState> rows) const;
  std::unique_ptr<CarFollowingModel> learned_;
  SupportBlend blend_;
  EnvelopePolicy policy_;
};

class NetModel;
// The network a model file's model drives with: the model itself, or a blend's learned part; null
// for anything else (a physical law).
const NetModel* network_of(const CarFollowingModel& model);

// The samples (v, z) of the train rows of `runs`-like data: z = the ACC gap law at each row.
void support_samples(const AccParams& physics, std::span<const double> s, std::span<const double> v,
                     std::span<const double> vl, std::vector<double>& v_out, std::vector<double>& z_out);

}  // namespace racer
