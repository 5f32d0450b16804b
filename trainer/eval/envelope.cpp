#include "eval/envelope.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "common/error.h"

namespace racer {
namespace {

void read_range(const nlohmann::json& env, const char* key, double& lo, double& hi, const std::string& source,
                const std::string& path) {
  if (!env.contains(key)) return;
  const auto& r = env.at(key);
  if (!r.is_array() || r.size() != 2 || !r[0].is_number() || !r[1].is_number()) {
    throw InputError(source, 0, path + "." + key, "expected [low, high] (two numbers)");
  }
  const double a = r[0].get<double>(), b = r[1].get<double>();
  if (!std::isfinite(a) || !std::isfinite(b) || !(a < b)) {
    throw InputError(source, 0, path + "." + key, "expected finite numbers with low < high");
  }
  lo = a;
  hi = b;
}

}  // namespace

Envelope Envelope::from_meta(const nlohmann::json& meta, const std::string& source) {
  Envelope e;
  if (!meta.is_object()) return e;
  const nlohmann::json* env = nullptr;
  std::string path;
  if (meta.contains("envelope")) {
    env = &meta.at("envelope");
    path = "meta.envelope";
  } else if (meta.contains("training") && meta.at("training").is_object() && meta.at("training").contains("envelope")) {
    env = &meta.at("training").at("envelope");
    path = "meta.training.envelope";
  }
  if (env == nullptr) return e;
  if (!env->is_object()) throw InputError(source, 0, path, "expected an object with s, v, r ranges");
  read_range(*env, "s", e.s_min, e.s_max, source, path);
  read_range(*env, "v", e.v_min, e.v_max, source, path);
  read_range(*env, "r", e.r_min, e.r_max, source, path);
  e.from_model = true;
  return e;
}

nlohmann::json Envelope::to_json() const {
  return {{"s", {s_min, s_max}}, {"v", {v_min, v_max}}, {"r", {r_min, r_max}}, {"from_model", from_model}};
}

nlohmann::json training_envelope(const Runs& runs) {
  double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
  for (const RowSpan& sp : runs.split.train) {
    const Trajectory& tr = runs.file(sp);
    for (std::size_t i = sp.lo; i < sp.hi; ++i) {
      const double x[3] = {tr.s[i], tr.v[i], tr.r(i)};
      for (int k = 0; k < 3; ++k) {
        lo[k] = std::min(lo[k], x[k]);
        hi[k] = std::max(hi[k], x[k]);
      }
    }
  }
  for (int k = 0; k < 3; ++k)
    if (!(lo[k] < hi[k])) {  // a constant column: a range of zero width is not a valid envelope
      lo[k] -= 0.5;
      hi[k] += 0.5;
    }
  return {{"s", {lo[0], hi[0]}}, {"v", {lo[1], hi[1]}}, {"r", {lo[2], hi[2]}}, {"rows", "train"}};
}

unsigned envelope_exits(const Envelope& e, const CfState& x) {
  const double r = x.r();
  unsigned out = 0;
  if (x.s < e.s_min) out |= kBelowSMin;
  if (x.s > e.s_max) out |= kAboveSMax;
  if (x.v < e.v_min) out |= kBelowVMin;
  if (x.v > e.v_max) out |= kAboveVMax;
  if (r < e.r_min) out |= kBelowRMin;
  if (r > e.r_max) out |= kAboveRMax;
  return out;
}

std::string describe_exits(unsigned exits) {
  static const char* const names[] = {"s < s_min", "s > s_max", "v < v_min", "v > v_max", "r < r_min", "r > r_max"};
  std::string out;
  for (unsigned i = 0; i < 6; ++i) {
    if (exits & (1u << i)) out += (out.empty() ? "" : ", ") + std::string(names[i]);
  }
  return out;
}

EnvelopePolicy::EnvelopePolicy(Envelope envelope, EnvelopePolicyOptions options) : env_(envelope), opt_(options) {
  margin_v_ = std::clamp(opt_.take_back_margin_v, 0.0, 0.1 * (env_.v_max - env_.v_min));
  margin_s_ = std::clamp(opt_.take_back_margin_s, 0.0, 0.1 * (env_.s_max - env_.s_min));
}

CfState EnvelopePolicy::feed(const CfState& x) const {
  CfState c = x;  // the set speed is the driver's setting, not a state to clamp: it passes through
  c.s = std::clamp(x.s, env_.s_min, env_.s_max);
  c.v = std::clamp(x.v, env_.v_min, env_.v_max);
  c.vl = c.v + std::clamp(x.r(), env_.r_min, env_.r_max);
  return c;
}

void EnvelopePolicy::feed(std::span<CfState> window) const {
  for (CfState& x : window) x = feed(x);
}

bool EnvelopePolicy::may_take_back(const CfState& x) const {
  return x.s >= env_.s_min + margin_s_ && x.v >= env_.v_min + margin_v_ && x.v <= env_.v_max - margin_v_;
}

bool HandoverLatch::update(const EnvelopePolicy& policy, const CfState& now, int hold) {
  if (!handed_) {
    if (policy.hands_over(now)) {
      handed_ = true;
      inside_ = 0;
    }
    return !handed_;
  }
  inside_ = policy.may_take_back(now) ? inside_ + 1 : 0;
  if (inside_ >= std::max(1, hold)) handed_ = false;
  return !handed_;
}

}  // namespace racer
