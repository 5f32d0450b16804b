#include "runtime/support_blend.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "common/error.h"
#include "runtime/net_model.h"

namespace racer {
namespace {

// Slack on the gate's slope check: the node values are computed in double from the same ramps.
constexpr double kSlopeSlack = 1e-9;

int cells(double lo, double hi, double step) { return static_cast<int>(std::lround((hi - lo) / step)); }

void check_axis(double lo, double hi, double step, const JsonFields& f, const char* key) {
  if (!(std::isfinite(lo) && std::isfinite(hi) && std::isfinite(step) && lo < hi && step > 0)) {
    f.fail(key, "expected [lo, hi, step] with lo < hi and step > 0");
  }
  const double n = (hi - lo) / step;
  if (std::abs(n - std::round(n)) > 1e-6 || std::lround(n) < 1 || n > 1024) {
    f.fail(key, "(hi - lo) / step must be a whole number from 1 to 1024");
  }
}

}  // namespace

int SupportGrid::nv() const { return cells(spec_.v_lo, spec_.v_hi, spec_.v_step); }
int SupportGrid::nz() const { return cells(spec_.z_lo, spec_.z_hi, spec_.z_step); }

SupportGrid SupportGrid::from_samples(const SupportGridSpec& spec, std::span<const double> v, std::span<const double> z,
                                      double ramp_v, double ramp_z) {
  SupportGrid g;
  g.spec_ = spec;
  g.ramp_v_ = ramp_v;
  g.ramp_z_ = ramp_z;
  const int nv = g.nv(), nz = g.nz();
  std::vector<int> count(static_cast<std::size_t>(nv) * static_cast<std::size_t>(nz), 0);
  for (std::size_t i = 0; i < v.size() && i < z.size(); ++i) {
    if (!std::isfinite(v[i]) || !std::isfinite(z[i])) continue;
    // A sample beyond the grid counts in its edge cell: the grid is wide enough for any real ACC
    // (v to 50 m/s, z to +-12 m/s^2), and an edge cell is still far from every state the car meets.
    const int iv = std::clamp(static_cast<int>(std::floor((v[i] - spec.v_lo) / spec.v_step)), 0, nv - 1);
    const int iz = std::clamp(static_cast<int>(std::floor((z[i] - spec.z_lo) / spec.z_step)), 0, nz - 1);
    ++count[static_cast<std::size_t>(iv) * static_cast<std::size_t>(nz) + static_cast<std::size_t>(iz)];
  }
  g.occupied_.assign(count.size(), 0);
  for (std::size_t c = 0; c < count.size(); ++c) g.occupied_[c] = count[c] >= spec.min_count ? 1 : 0;
  g.build_gate();
  return g;
}

void SupportGrid::build_gate() {
  const int nv = this->nv(), nz = this->nz();
  occupied_count_ = static_cast<std::size_t>(std::count(occupied_.begin(), occupied_.end(), std::uint8_t{1}));
  node_gate_.assign(static_cast<std::size_t>(nv + 1) * static_cast<std::size_t>(nz + 1), 0.0);
  // The weighted Chebyshev distance from a node to the nearest occupied cell, separably: per row of
  // cells, the z-distance from every z-node to that row's nearest occupied cell (two sweeps), then
  // per node the smallest max(v-distance to the row, that z-distance). O(nv^2 nz), not O(cells^2):
  // a file's ramps cannot make the load slow.
  const std::size_t nodes_z = static_cast<std::size_t>(nz + 1);
  std::vector<double> row_dz(static_cast<std::size_t>(nv) * nodes_z, std::numeric_limits<double>::infinity());
  for (int iv = 0; iv < nv; ++iv) {
    double* dz = row_dz.data() + static_cast<std::size_t>(iv) * nodes_z;
    const std::uint8_t* occ = occupied_.data() + static_cast<std::size_t>(iv) * static_cast<std::size_t>(nz);
    // Node b is the lower edge of cell b and the upper edge of cell b - 1: inside either, distance 0.
    double last_upper = -std::numeric_limits<double>::infinity();  // z of the upper edge of the last occupied cell below
    for (int b = 0; b <= nz; ++b) {
      const double z = spec_.z_lo + b * spec_.z_step;
      if (b < nz && occ[b]) last_upper = spec_.z_lo + (b + 1) * spec_.z_step;
      if (b > 0 && occ[b - 1]) last_upper = z;
      dz[b] = std::max(0.0, z - last_upper) / ramp_z_;
    }
    double next_lower = std::numeric_limits<double>::infinity();  // z of the lower edge of the next occupied cell above
    for (int b = nz; b >= 0; --b) {
      const double z = spec_.z_lo + b * spec_.z_step;
      if (b < nz && occ[b]) next_lower = z;
      dz[b] = std::min(dz[b], std::max(0.0, next_lower - z) / ramp_z_);
    }
  }
  for (int a = 0; a <= nv; ++a) {
    const double v = spec_.v_lo + a * spec_.v_step;
    double* out = node_gate_.data() + static_cast<std::size_t>(a) * nodes_z;
    for (int iv = 0; iv < nv; ++iv) {
      const double v0 = spec_.v_lo + iv * spec_.v_step, v1 = v0 + spec_.v_step;
      const double dv = std::max({0.0, v0 - v, v - v1}) / ramp_v_;
      if (dv >= 1.0) continue;  // beyond one ramp in v: this row cannot lift a gate above 0
      const double* dz = row_dz.data() + static_cast<std::size_t>(iv) * nodes_z;
      for (std::size_t b = 0; b < nodes_z; ++b) out[b] = std::max(out[b], 1.0 - std::max(dv, dz[b]));
    }
  }
}

double SupportGrid::gate(double v, double z) const {
  const int nv = this->nv(), nz = this->nz();
  if (node_gate_.empty() || nv < 1 || nz < 1 || std::isnan(v) || std::isnan(z)) return 0.0;
  // Beyond the grid the gate keeps its edge value (constant: no slope to account for).
  const double fv = std::clamp((v - spec_.v_lo) / spec_.v_step, 0.0, static_cast<double>(nv));
  const double fz = std::clamp((z - spec_.z_lo) / spec_.z_step, 0.0, static_cast<double>(nz));
  const int a = std::min(static_cast<int>(fv), nv - 1), b = std::min(static_cast<int>(fz), nz - 1);
  const double tv = fv - a, tz = fz - b;
  const std::size_t row = static_cast<std::size_t>(nz + 1);
  const double* n0 = node_gate_.data() + static_cast<std::size_t>(a) * row + static_cast<std::size_t>(b);
  const double* n1 = n0 + row;
  return (1 - tv) * ((1 - tz) * n0[0] + tz * n0[1]) + tv * ((1 - tz) * n1[0] + tz * n1[1]);
}

bool SupportGrid::occupied(double v, double z) const {
  const int nv = this->nv(), nz = this->nz();
  const int iv = static_cast<int>(std::floor((v - spec_.v_lo) / spec_.v_step));
  const int iz = static_cast<int>(std::floor((z - spec_.z_lo) / spec_.z_step));
  if (iv < 0 || iv >= nv || iz < 0 || iz >= nz) return false;
  return occupied_[static_cast<std::size_t>(iv) * static_cast<std::size_t>(nz) + static_cast<std::size_t>(iz)] != 0;
}

std::array<double, 2> SupportGrid::max_slopes() const {
  const int nv = this->nv(), nz = this->nz();
  const std::size_t row = static_cast<std::size_t>(nz + 1);
  double sv = 0, sz = 0;
  for (int a = 0; a <= nv; ++a)
    for (int b = 0; b <= nz; ++b) {
      const double e = node_gate_[static_cast<std::size_t>(a) * row + static_cast<std::size_t>(b)];
      if (a < nv) sv = std::max(sv, std::abs(node_gate_[static_cast<std::size_t>(a + 1) * row + static_cast<std::size_t>(b)] - e));
      if (b < nz) sz = std::max(sz, std::abs(node_gate_[static_cast<std::size_t>(a) * row + static_cast<std::size_t>(b + 1)] - e));
    }
  return {sv / spec_.v_step, sz / spec_.z_step};
}

nlohmann::json SupportGrid::to_json() const {
  const int nv = this->nv(), nz = this->nz();
  nlohmann::json runs = nlohmann::json::array();
  for (int iv = 0; iv < nv; ++iv) {
    for (int iz = 0; iz < nz;) {
      if (!occupied_[static_cast<std::size_t>(iv) * static_cast<std::size_t>(nz) + static_cast<std::size_t>(iz)]) {
        ++iz;
        continue;
      }
      int last = iz;
      while (last + 1 < nz && occupied_[static_cast<std::size_t>(iv) * static_cast<std::size_t>(nz) + static_cast<std::size_t>(last + 1)]) ++last;
      runs.push_back({iv, iz, last});
      iz = last + 1;
    }
  }
  return {{"coordinates", "v (m/s), z = the ACC gap law's command (m/s^2)"},
          {"v", {spec_.v_lo, spec_.v_hi, spec_.v_step}},
          {"z", {spec_.z_lo, spec_.z_hi, spec_.z_step}},
          {"min_count", spec_.min_count},
          {"ramp_v", ramp_v_},
          {"ramp_z", ramp_z_},
          {"occupied_cells", occupied_count_},
          {"cells", runs}};
}

SupportGrid SupportGrid::from_json(const nlohmann::json& j, const JsonFields& f) {
  SupportGrid g;
  const std::vector<double> v = f.numbers(j, "v"), z = f.numbers(j, "z");
  if (v.size() != 3) f.fail("v", "expected [lo, hi, step]");
  if (z.size() != 3) f.fail("z", "expected [lo, hi, step]");
  check_axis(v[0], v[1], v[2], f, "v");
  check_axis(z[0], z[1], z[2], f, "z");
  g.spec_ = {v[0], v[1], v[2], z[0], z[1], z[2], static_cast<int>(f.integer(j, "min_count"))};
  g.ramp_v_ = f.number(j, "ramp_v");
  g.ramp_z_ = f.number(j, "ramp_z");
  if (!(g.ramp_v_ > 0)) f.fail("ramp_v", "must be > 0");
  if (!(g.ramp_z_ > 0)) f.fail("ramp_z", "must be > 0");
  if (g.spec_.min_count < 1) f.fail("min_count", "must be >= 1");
  const int nv = g.nv(), nz = g.nz();
  // The gate is computed on load: bound its work (a grid of the default size has 50 x 96 cells).
  if (static_cast<long long>(nv) * nz > 200000) f.fail("z", "the grid has more than 200000 cells");
  g.occupied_.assign(static_cast<std::size_t>(nv) * static_cast<std::size_t>(nz), 0);
  if (!j.contains("cells") || !j.at("cells").is_array()) f.fail("cells", "expected an array of [iv, iz_first, iz_last]");
  const auto& runs = j.at("cells");
  for (std::size_t k = 0; k < runs.size(); ++k) {
    const auto& r = runs[k];
    const std::string at = "cells[" + std::to_string(k) + "]";
    if (!r.is_array() || r.size() != 3 || !r[0].is_number_integer() || !r[1].is_number_integer() || !r[2].is_number_integer()) {
      f.fail(at, "expected [iv, iz_first, iz_last] (integers)");
    }
    const long long iv = r[0].get<long long>(), a = r[1].get<long long>(), b = r[2].get<long long>();
    if (iv < 0 || iv >= nv || a < 0 || b < a || b >= nz) f.fail(at, "is outside the grid");
    for (long long iz = a; iz <= b; ++iz) g.occupied_[static_cast<std::size_t>(iv * nz + iz)] = 1;
  }
  g.build_gate();
  return g;
}

std::array<double, 2> SupportBlend::ramps(const AccParams& physics, double band) {
  const auto slopes = acc_gap_law_min_slopes(physics);  // T k_s, k_s, k_v
  return {2.0 * band / slopes[0], 2.0 * band};
}

double SupportBlend::gate(const CfState& x) const {
  return support.gate(x.v, acc_gap_law(physics, x.s, x.v, x.r()));
}

double SupportBlend::bolder_factor(const CfState& x) const {
  const auto open = [](double beyond) { return std::clamp(1.0 - beyond / kClampRamp, 0.0, 1.0); };
  return open(std::max(0.0, x.v - envelope.v_max)) * open(std::max(0.0, envelope.s_min - x.s)) *
         open(std::max(0.0, envelope.r_min - x.r()));
}

double SupportBlend::command(double learned, const CfState& x) const {
  const double z = acc_gap_law(physics, x.s, x.v, x.r());
  const double e = support.gate(x.v, z);
  // std::clamp keeps a NaN: a learned part that failed releases the car, as a bare model would.
  const double c = std::clamp(learned, z - band * e, z + band * e * bolder_factor(x));
  return std::isnan(c) ? c : acc_arbitrate(physics, c, x.s, x.v, x.r(), x.set_speed);
}

nlohmann::json SupportBlend::to_json() const {
  return {{"physics", {{"law", "acc"}, {"params", acc_params_to_json(physics)}}},
          {"band", band},
          {"envelope", envelope.to_json()},
          {"support", support.to_json()}};
}

SupportBlend SupportBlend::from_json(const nlohmann::json& j, const JsonFields& f) {
  SupportBlend b;
  const JsonFields pf = f.child("physics");
  const nlohmann::json& phys = f.object(j, "physics");
  if (pf.string(phys, "law") != "acc") pf.fail("law", "must be \"acc\" (the car's ACC law, models/acc.h)");
  b.physics = acc_params_from_json(pf.object(phys, "params"), pf.child("params"));
  b.band = f.number(j, "band");
  if (!(b.band > 0)) f.fail("band", "must be > 0 (m/s^2)");
  b.envelope = Envelope::from_meta(nlohmann::json{{"envelope", f.object(j, "envelope")}}, f.file);
  b.support = SupportGrid::from_json(f.object(j, "support"), f.child("support"));
  // The guarantee: the gate may be no steeper than the physics and the band allow.
  const auto allowed = ramps(b.physics, b.band);
  const auto steepest = b.support.max_slopes();
  if (steepest[0] > (1.0 / allowed[0]) * (1 + kSlopeSlack) + kSlopeSlack) {
    f.child("support").fail("ramp_v", "the gate changes by " + std::to_string(steepest[0]) +
                                          " per m/s, more than the ACC law and band allow (1 / " +
                                          std::to_string(allowed[0]) + "): the blend could break da/dv <= 0");
  }
  if (steepest[1] > (1.0 / allowed[1]) * (1 + kSlopeSlack) + kSlopeSlack) {
    f.child("support").fail("ramp_z", "the gate changes by " + std::to_string(steepest[1]) +
                                          " per m/s^2, more than the band allows (1 / " + std::to_string(allowed[1]) +
                                          "): the blend could break the constraints");
  }
  return b;
}

SupportBlendModel::SupportBlendModel(std::unique_ptr<CarFollowingModel> learned, SupportBlend blend)
    : learned_(std::move(learned)), blend_(std::move(blend)), policy_(blend_.envelope) {}

std::span<const CfState> SupportBlendModel::fed(std::span<const CfState> rows) const {
  thread_local std::vector<CfState> scratch;
  scratch.assign(rows.begin(), rows.end());
  policy_.feed(std::span<CfState>(scratch));
  return scratch;
}

double SupportBlendModel::acceleration(std::span<const CfState> history) const {
  const double learned = learned_->acceleration(fed(history));
  return blend_.command(learned, history.back());
}

void SupportBlendModel::acceleration_batch(std::span<const CfState> histories, std::span<double> out) const {
  learned_->acceleration_batch(fed(histories), out);
  const std::size_t h = static_cast<std::size_t>(history_length());
  for (std::size_t i = 0; i < out.size(); ++i) out[i] = blend_.command(out[i], histories[i * h + h - 1]);
}

void SupportBlendModel::learned_shares(std::span<const CfState> current, std::span<double> out) const {
  for (std::size_t i = 0; i < out.size(); ++i) out[i] = blend_.gate(current[i]);
}

void SupportBlendModel::start_states(std::span<const CfState> windows, std::span<double* const> states) const {
  learned_->start_states(fed(windows), states);
}

void SupportBlendModel::step_accelerations(std::span<const CfState> current, std::span<const double* const> states,
                                           std::span<double> out) const {
  learned_->step_accelerations(fed(current), states, out);
  for (std::size_t i = 0; i < out.size(); ++i) out[i] = blend_.command(out[i], current[i]);
}

void SupportBlendModel::advance_states(std::span<const CfState> current, std::span<double* const> states) const {
  learned_->advance_states(fed(current), states);
}

std::unique_ptr<CarFollowingModel> SupportBlendModel::clone() const {
  return std::make_unique<SupportBlendModel>(learned_->clone(), blend_);
}

const NetModel* network_of(const CarFollowingModel& model) {
  if (const auto* blended = dynamic_cast<const SupportBlendModel*>(&model)) return network_of(blended->learned_model());
  return dynamic_cast<const NetModel*>(&model);
}

void support_samples(const AccParams& physics, std::span<const double> s, std::span<const double> v,
                     std::span<const double> vl, std::vector<double>& v_out, std::vector<double>& z_out) {
  for (std::size_t i = 0; i < s.size(); ++i) {
    v_out.push_back(v[i]);
    z_out.push_back(acc_gap_law(physics, s[i], v[i], vl[i] - v[i]));
  }
}

}  // namespace racer
