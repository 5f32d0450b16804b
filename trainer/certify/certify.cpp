#include "certify/certify.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>

#include "certify/branch_and_bound.h"
#include "certify/counterexample_search.h"
#include "certify/fp32_path.h"
#include "certify/net_bounds.h"
#include "common/error.h"
#include "common/timing.h"
#include "eval/envelope.h"
#include "models/acc.h"
#include "models/ovrv.h"
#include "runtime/net_model.h"
#include "runtime/support_blend.h"

namespace racer {
namespace {

using Clock = std::chrono::steady_clock;

constexpr const char* kConstraintNames[3] = {"da/dv<=0", "da/ds>=0", "da/dr>=0"};
constexpr const char* kDerivativeNames[2] = {"total", "phy"};

std::vector<int> requested_derivatives(DerivativeSet s) {
  if (s == DerivativeSet::kTotal) return {kTotalDerivative};
  if (s == DerivativeSet::kPhy) return {kPhyDerivative};
  return {kTotalDerivative, kPhyDerivative};
}

void check_options(const CertifyOptions& o) {
  for (std::size_t k = 0; k < 3; ++k)
    if (!(std::isfinite(o.box.lo[k]) && std::isfinite(o.box.hi[k]) && o.box.lo[k] <= o.box.hi[k]))
      throw InputError("", 0, "--box", "box '" + format_state_box(o.box) + "' has an empty or non-finite range");
  if (!(o.budget_s > 0) || !std::isfinite(o.budget_s))
    throw InputError("", 0, "--budget", "must be a positive number of seconds");
  if (o.max_boxes < 1) throw InputError("", 0, "--max-boxes", "must be >= 1");
  if (o.search_samples < 1 || o.search_samples > 1000000) throw InputError("", 0, "--samples", "must be 1..1000000");
}

std::string claim_text(const CertifyOptions& o, bool memoryless) {
  std::string c = "for every current state in the box " + format_state_box(o.box);
  if (memoryless) {
    c += " (the model reads the current state only, so histories do not matter)";
  } else if (o.history == HistoryClaim::kAny) {
    c += " and EVERY history (any past window rows, physical or not, inside the box or not)";
  } else {
    c += " and every history whose rows all lie in the box (s, v, r in range, leader speed v + r)";
  }
  return c + ": 'total' differentiates w.r.t. the current state (X_phy and the window's current row, "
             "history fixed), 'phy' w.r.t. X_phy alone; v moves at fixed r, r at fixed v";
}

std::vector<ConstraintVerdict> blank_verdicts(const std::vector<int>& derivs) {
  std::vector<ConstraintVerdict> v;
  for (int d : derivs)
    for (int j = 0; j < 3; ++j) {
      ConstraintVerdict c;
      c.constraint = kConstraintNames[j];
      c.derivative = kDerivativeNames[d];
      v.push_back(c);
    }
  return v;
}

// A memoryless law whose derivatives take only a few constant values (the slopes of its linear
// pieces): the worst of them over the whole state space, d = (max da/dv, min da/ds, min da/dr), is
// a bound for every box and history (both derivative kinds alike).
CertifyReport certify_piecewise_linear(const CarFollowingModel& m, const std::array<double, 3>& d,
                                       const CertifyOptions& o, Clock::time_point t0) {
  CertifyReport rep;
  rep.kind = m.kind();
  rep.options = o;
  rep.claim = claim_text(o, true);
  const auto derivs = requested_derivatives(o.derivatives);
  rep.verdicts = blank_verdicts(derivs);
  CfState centre;
  centre.s = 0.5 * (o.box.lo[0] + o.box.hi[0]);
  centre.v = 0.5 * (o.box.lo[1] + o.box.hi[1]);
  centre.vl = centre.v + 0.5 * (o.box.lo[2] + o.box.hi[2]);
  for (std::size_t i = 0; i < rep.verdicts.size(); ++i) {
    auto& v = rep.verdicts[i];
    const int j = static_cast<int>(i % 3);
    const double excess = violation(j, d[j]);
    v.bound = d[j];
    v.box_bound = d[j];
    v.centre_bound = d[j];
    v.boxes = 1;
    if (excess <= 0) {
      v.status = ConstraintVerdict::kProved;
      v.proved_fraction = 1;
    } else {
      v.proved_fraction = 0;
      v.bound = std::numeric_limits<double>::quiet_NaN();
      if (excess > kViolationTol) {
        v.status = ConstraintVerdict::kRefuted;
        v.counterexample = make_counterexample(m, {centre}, j, derivs[i / 3], d[j]);
      }
    }
    v.seconds = seconds_since(t0);
  }
  rep.boxes = 1;
  rep.seconds = seconds_since(t0);
  return rep;
}

CertifyReport certify_net(const NetModel& net, const CertifyOptions& o, Clock::time_point t0) {
  CertifyReport rep;
  rep.kind = net.kind();
  rep.options = o;
  rep.claim = claim_text(o, false);
  if (net.spec().seq_increments) {
    rep.claim += "; this network's LSTM reads the changes between window rows, so 'phy' is also the "
                 "derivative w.r.t. a persistent change of state (every row moved alike, history of changes fixed)";
  }
  if (net.spec().streaming) {
    rep.claim += "; this network streams (its LSTM state is carried from step to step and reads only past "
                 "states), so 'every history' is every LSTM state: any last-layer h with |h| <= 1";
  }
  const auto derivs = requested_derivatives(o.derivatives);
  // The root box's bounds first: what they already prove needs no counterexample search (a net
  // rational by construction is then certified in milliseconds). The history bounds are computed
  // once, here, and serve every box.
  NetBounder root_bounder(net.spec(), net.weights(), o.history, o.box);
  const NetDerivativeBounds root = root_bounder.bounds(o.box);
  StateBox centre;
  for (std::size_t k = 0; k < 3; ++k) centre.lo[k] = centre.hi[k] = 0.5 * (o.box.lo[k] + o.box.hi[k]);
  const NetDerivativeBounds at_centre = root_bounder.bounds(centre);
  std::vector<ProblemState> problems;
  std::vector<SearchTarget> targets;
  std::vector<std::size_t> target_problem;
  for (int d : derivs)
    for (int j = 0; j < 3; ++j) {
      ProblemState ps;
      ps.derivative = d;
      ps.direction = j;
      const iv::Interval b = root.d[static_cast<std::size_t>(d)][static_cast<std::size_t>(j)];
      if ((j == 0 ? b.hi : -b.lo) > 0) {
        targets.push_back({d, j});
        target_problem.push_back(problems.size());
      }
      problems.push_back(ps);
    }

  // Counterexample search first (at most 30% of the budget), so a violation is found fast.
  const auto search_deadline =
      t0 + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(0.3 * o.budget_s));
  const auto found = targets.empty() ? std::vector<SearchBest>{}
                                     : search_counterexamples(net.spec(), net.weights(), o.box, o.history, targets,
                                                              o.search_samples, o.seed, search_deadline);
  for (std::size_t t = 0; t < targets.size(); ++t)
    if (found[t].violation > kViolationTol) {
      ProblemState& ps = problems[target_problem[t]];
      // Refuted only when the finite difference of the runtime model confirms the autodiff too (a
      // near-flat direction could otherwise be "refuted" by rounding); else the search goes on.
      Counterexample ce = make_counterexample(net, found[t].window, ps.direction, ps.derivative, found[t].derivative);
      if (!ce.fd_agrees) continue;
      ps.refuted = true;
      ps.seconds = seconds_since(t0);
      ps.ce = std::move(ce);
    }

  rep.boxes = branch_and_bound(net, o, problems, t0, root_bounder);
  rep.seconds = seconds_since(t0);

  rep.verdicts = blank_verdicts(derivs);
  for (std::size_t p = 0; p < problems.size(); ++p) {
    const ProblemState& ps = problems[p];
    ConstraintVerdict& v = rep.verdicts[p];
    const double sign = ps.direction == 0 ? 1.0 : -1.0;  // excess -> derivative bound
    v.bound = ps.proved_volume > 0 ? sign * ps.proved_worst : std::numeric_limits<double>::quiet_NaN();
    v.box_bound = sign * ps.box_worst;
    const iv::Interval cb =
        at_centre.d[static_cast<std::size_t>(ps.derivative)][static_cast<std::size_t>(ps.direction)];
    v.centre_bound = ps.direction == 0 ? cb.hi : cb.lo;
    v.proved_fraction = std::min(1.0, ps.proved_volume);
    v.boxes = ps.boxes;
    v.counterexample = ps.ce;
    if (ps.refuted) {
      v.status = ConstraintVerdict::kRefuted;
    } else if (!ps.unresolved) {
      v.status = ConstraintVerdict::kProved;
      v.proved_fraction = 1;
    } else {
      v.status = ConstraintVerdict::kUnknown;
    }
    v.seconds = ps.seconds >= 0 ? ps.seconds : rep.seconds;
  }
  return rep;
}

nlohmann::json num(double x) { return std::isfinite(x) ? nlohmann::json(x) : nlohmann::json(nullptr); }

}  // namespace

const char* to_string(ConstraintVerdict::Status s) {
  switch (s) {
    case ConstraintVerdict::kProved: return "proved";
    case ConstraintVerdict::kRefuted: return "refuted";
    case ConstraintVerdict::kUnknown: break;
  }
  return "unknown";
}

const char* to_string(Fp32PathVerdict::Status s) {
  switch (s) {
    case Fp32PathVerdict::kProved: return "proved";
    case Fp32PathVerdict::kRefuted: return "refuted";
    case Fp32PathVerdict::kNotClaimed: break;
  }
  return "not_claimed";
}

// A refuted fp32 path is a refutation like any other: it is the function that drives.
bool CertifyReport::all_proved() const {
  return std::all_of(verdicts.begin(), verdicts.end(),
                     [](const ConstraintVerdict& v) { return v.status == ConstraintVerdict::kProved; }) &&
         !(fp32 && fp32->status == Fp32PathVerdict::kRefuted);
}

bool CertifyReport::any_refuted() const {
  return std::any_of(verdicts.begin(), verdicts.end(),
                     [](const ConstraintVerdict& v) { return v.status == ConstraintVerdict::kRefuted; }) ||
         (fp32 && fp32->status == Fp32PathVerdict::kRefuted);
}

nlohmann::json CertifyReport::to_json() const {
  using nlohmann::json;
  const auto& b = options.box;
  json vs = json::array();
  for (const auto& v : verdicts) {
    json j = {{"constraint", v.constraint},
              {"derivative", v.derivative},
              {"status", to_string(v.status)},
              {"bound", num(v.bound)},
              {"box_bound", num(v.box_bound)},
              {"centre_bound", num(v.centre_bound)},
              {"proved_fraction", v.proved_fraction},
              {"boxes", v.boxes},
              {"seconds", v.seconds}};
    if (v.counterexample) {
      const auto& c = *v.counterexample;
      json rows = json::array();
      for (const auto& r : c.window) rows.push_back({r[0], r[1], r[2]});
      j["counterexample"] = {{"s", c.s},
                             {"v", c.v},
                             {"r", c.r},
                             {"window", rows},
                             {"window_columns", {"s", "v", "vl"}},
                             {"derivative", c.derivative},
                             {"fd_derivative", c.fd_derivative},
                             {"fd_method", c.fd_method},
                             {"fd_agrees", c.fd_agrees}};
    } else {
      j["counterexample"] = nullptr;
    }
    vs.push_back(std::move(j));
  }
  json fp32_json = nullptr;
  if (fp32) {
    json ce = nullptr;
    if (fp32->counterexample) {
      const auto& c = *fp32->counterexample;
      json rows = json::array();
      for (const auto& r : c.window) rows.push_back({r[0], r[1], r[2]});
      ce = {{"coordinate", c.coordinate}, {"from", c.from},     {"to", c.to},
            {"a_from", c.a_from},         {"a_to", c.a_to},     {"window", rows},
            {"window_columns", {"s", "v", "vl"}}};
    }
    fp32_json = {{"status", to_string(fp32->status)},
                 {"argument", fp32->argument},
                 {"pairs", fp32->pairs},
                 {"worst_wrong_way", fp32->worst_wrong_way},
                 {"counterexample", ce}};
  }
  const char* derivs = options.derivatives == DerivativeSet::kBoth    ? "both"
                       : options.derivatives == DerivativeSet::kTotal ? "total"
                                                                       : "phy";
  return {{"kind", kind},
          {"box", {{"s", {b.lo[0], b.hi[0]}}, {"v", {b.lo[1], b.hi[1]}}, {"r", {b.lo[2], b.hi[2]}}}},
          {"history", options.history == HistoryClaim::kAny ? "any" : "box"},
          {"derivatives", derivs},
          {"claim", claim},
          {"budget_s", options.budget_s},
          {"max_boxes", options.max_boxes},
          {"seed", options.seed},
          {"search_samples", options.search_samples},
          {"violation_tolerance", kViolationTol},
          {"boxes", boxes},
          {"seconds", seconds},
          {"all_proved", all_proved()},
          {"verdicts", vs},
          {"fp32_path", fp32_json}};
}

StateBox runtime_state_box(const CarFollowingModel& model, const nlohmann::json& meta, const std::string& source) {
  const auto box_of = [](const Envelope& e) {
    return StateBox{{e.s_min, e.v_min, e.r_min}, {e.s_max, e.v_max, e.r_max}};
  };
  if (const auto* blended = dynamic_cast<const SupportBlendModel*>(&model)) return box_of(blended->blend().envelope);
  if (model.defined_everywhere()) return box_of(Envelope{});
  return box_of(Envelope::from_meta(meta, source));
}

CertifyReport certify(const CarFollowingModel& model, const CertifyOptions& o) {
  const auto t0 = Clock::now();
  if (const auto* blended = dynamic_cast<const SupportBlendModel*>(&model)) {
    // Every state the learned part reads is clamped into its envelope, so proving it over that box
    // proves it for every state; the band around the car's ACC law and the law itself keep the
    // signs by construction (runtime/support_blend.h; the file's loader checked the gate's ramps).
    check_options(o);
    const Envelope& e = blended->blend().envelope;
    CertifyOptions inner = o;
    inner.box = runtime_state_box(*blended, {}, "");
    CertifyReport rep = certify(blended->learned_model(), inner);
    char box[160];
    std::snprintf(box, sizeof box, "s %.4g..%.4g m, v %.4g..%.4g m/s, r %.4g..%.4g m/s", e.s_min, e.s_max, e.v_min,
                  e.v_max, e.r_min, e.r_max);
    rep.claim = std::string("for every state (any s, v, r) of the blended model: its learned part, whose inputs are "
                            "clamped into its envelope (") +
                box + "), " + rep.claim +
                "; the band around the car's ACC law and the law are rational by construction";
    return rep;
  }
  if (const auto* net = dynamic_cast<const NetModel*>(&model)) {
    check_options(o);
    // The finite differences that confirm a counterexample need the double reference: fp32 rounding
    // (~1e-7 m/s^2) over a 1e-3 step would put ~1e-4 of noise into the derivative.
    const NetModel reference(net->kind(), net->spec(), net->weights(), NetPrecision::kDouble);
    CertifyReport rep = certify_net(reference, o, t0);
    rep.fp32 = check_fp32_path(*net, o.box, o.history, o.fp32_samples, o.seed);
    rep.seconds = seconds_since(t0);
    return rep;
  }
  if (const auto* ovrv = dynamic_cast<const OvrvModel*>(&model)) {
    // OVRV: a = k1 (s - eta - tau v) + k2 r, one linear piece.
    check_options(o);
    const auto& p = ovrv->params();
    return certify_piecewise_linear(*ovrv, {-p.k1 * p.tau, p.k1, p.k2}, o, t0);
  }
  if (const auto* acc = dynamic_cast<const AccModel*>(&model)) {
    // The ACC law (models/acc.h): pieces with slopes (-k_set, 0, 0) (speed control), the gap law's
    // (-T (k_s [+ k_ca_s]), k_s [+ k_ca_s], k_v [+ k_ca_v]), the closing brake's (0, >= 0, >= 0), the
    // safe speed's ([-k_safe, 0], >= 0, >= 0) and (0, 0, 0) at the limits: the worst over the
    // pieces, the 0s included.
    check_options(o);
    const auto& p = acc->params();
    const double dv = std::max({-p.k_set, -p.T * p.k_s, -p.T * (p.k_s + p.k_ca_s), 0.0});
    const double ds = std::min({0.0, p.k_s, p.k_s + p.k_ca_s});
    const double dr = std::min({0.0, p.k_v, p.k_v + p.k_ca_v});
    return certify_piecewise_linear(*acc, {dv, ds, dr}, o, t0);
  }
  throw InputError("", 0, "model",
                   "certify supports ovrv, acc and network models (nn, pinn, racer, ...), not '" + model.kind() + "'");
}

}  // namespace racer
