#include "calibrate/calibrate.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <span>

#include <ceres/ceres.h>

#include "calibrate/physical_laws.h"
#include "common/error.h"
#include "eval/rollout.h"

namespace racer {
namespace {

// Accel objective: one residual per row with a defined target, all in one block so Ceres
// evaluates the law once per row per iteration with a Jet of the parameter count.
template <class Law>
struct AccelResidual {
  std::vector<double> s, v, vl, a;
  template <class T>
  bool operator()(const T* p, T* r) const {
    for (std::size_t i = 0; i < s.size(); ++i) r[i] = Law::accel(p, T(s[i]), T(v[i]), T(vl[i])) - T(a[i]);
    return true;
  }
};

// Trajectory objective: residual j = simulated minus true spacing at each simulated row, from the
// same rollout() the evaluator runs, so its cost is the evaluator's spacing error.
// Several stretches: one rollout each, their residuals one after the other.
template <class Law>
struct TrajectoryResidual {
  std::vector<std::pair<const Trajectory*, RolloutSpan>> spans;
  Integrator integrator;
  template <class T>
  bool operator()(const T* p, T* r) const {
    std::vector<RolloutState<T>> states;
    for (const auto& [d, span] : spans) {
      const std::size_t first = static_cast<std::size_t>(span.warmup) - 1;
      rollout<T>(
          *d, span, integrator, /*clamp_v=*/true, states,
          [p](std::span<const RolloutState<T>> window) {
            const auto& x = window.back();
            return Law::accel(p, x.s, x.v, x.vl);
          },
          [&](std::size_t j, const T&, bool, const std::vector<RolloutState<T>>& st) {
            r[j - first] = st[j + 1].s - T(d->s[span.lo + j + 1]);
          });
      r += span.hi - span.lo - static_cast<std::size_t>(span.warmup);
    }
    return true;
  }
};

// The box a calibration searches: per coordinate [lo, hi], and the coordinates held at a value
// (lo == hi) rather than fitted. Fixed laws' boxes are their constants; the ACC law's comes from the
// data (acc_param_box). A start's NaN coordinate takes `start_default`.
template <int K>
struct ParamBox {
  std::array<double, K> lo{}, hi{}, start_default{};
  std::vector<int> fixed;
  bool is_fixed(int i) const { return std::find(fixed.begin(), fixed.end(), i) != fixed.end(); }
  nlohmann::json to_json(const std::array<const char*, K>& names) const {
    nlohmann::json out = nlohmann::json::object();
    for (int i = 0; i < K; ++i) {
      if (is_fixed(i)) out[names[i]] = {{"fixed", lo[i]}};
      else out[names[i]] = {lo[i], hi[i]};
    }
    return out;
  }
};

double percentile(std::vector<double> x, double q) {
  if (x.empty()) return std::numeric_limits<double>::quiet_NaN();
  const std::size_t k = std::min(x.size() - 1, static_cast<std::size_t>(q * static_cast<double>(x.size() - 1) + 0.5));
  std::nth_element(x.begin(), x.begin() + static_cast<std::ptrdiff_t>(k), x.end());
  return x[k];
}

// The ACC law's plausibility box from the rows it is calibrated on (physical_laws.h says why each).
ParamBox<AccLaw::kParams> acc_param_box(std::span<const CalibrationSpan> spans, int k) {
  std::vector<double> time_gaps, accels, standstill_gaps;
  double v_top = 0;
  for (const CalibrationSpan& sp : spans) {
    const Trajectory& d = *sp.d;
    for (std::size_t t = sp.lo; t < sp.hi; ++t) {
      v_top = std::max(v_top, d.v[t]);
      if (d.v[t] < 0.2 && d.vl[t] < 0.2 && d.s[t] > 0) standstill_gaps.push_back(d.s[t]);
      const double a = t + static_cast<std::size_t>(k) < sp.hi ? (*sp.a_target)[t] : std::nan("");
      if (!std::isfinite(a)) continue;
      accels.push_back(a);
      if (d.v[t] > 5.0 && std::abs(d.vl[t] - d.v[t]) < 0.3 && std::abs(a) < 0.2 && d.s[t] > 0) time_gaps.push_back(d.s[t] / d.v[t]);
    }
  }
  ParamBox<AccLaw::kParams> b;
  double t_lo = 0.6, t_hi = 3.0;
  if (time_gaps.size() >= 50) {
    t_lo = std::min(3.8, std::max(0.5, 0.75 * percentile(time_gaps, 0.10)));  // below t_hi's 4 s cap
    t_hi = std::min(4.0, std::max(percentile(time_gaps, 0.90), t_lo + 0.2));
  }
  const double t_mid = time_gaps.size() >= 50 ? std::clamp(0.8 * percentile(time_gaps, 0.5), t_lo, t_hi) : 1.2;
  const double a_max = std::clamp(accels.empty() ? 2.0 : percentile(accels, 0.999), 1.0, 3.5);
  const double b_max = std::clamp(accels.empty() ? 6.0 : -percentile(accels, 0.001), 6.0, 9.0);
  const double v_set_hi = v_top + 5.0;
  double s0_lo = 1.0, s0_hi = 8.0;
  if (standstill_gaps.size() >= 20) {  // the car was seen standing behind its leader: its own s0
    s0_lo = std::clamp(0.8 * percentile(standstill_gaps, 0.10), 0.5, 8.0);
    s0_hi = std::clamp(1.2 * percentile(standstill_gaps, 0.90), s0_lo + 0.5, 10.0);
  }
  //         T      s0   k_s   k_v   k_ca_s k_ca_v v_set     k_set a_max  b_max
  b.lo = {t_lo, s0_lo, 0.02, 0.05, 0.1, 0.1, v_top, 0.4, a_max, b_max};
  b.hi = {t_hi, s0_hi, 1.0, 1.5, 1.5, 1.5, v_set_hi, 0.4, a_max, b_max};
  b.start_default = {t_mid, std::clamp(3.0, s0_lo, s0_hi), 0.1, 0.3, 0.2, 0.3, v_top, 0.4, a_max, b_max};
  b.fixed = {7, 8, 9};
  return b;
}

template <class Law>
ParamBox<Law::kParams> param_box(std::span<const CalibrationSpan> spans, int k) {
  if constexpr (requires { Law::kDataBounds; }) {
    return acc_param_box(spans, k);
  } else {
    ParamBox<Law::kParams> b;
    b.lo = Law::kLower;
    b.hi = Law::kUpper;
    b.start_default = Law::kLower;
    return b;
  }
}

template <int K>
std::array<double, K> clamp_to_bounds(const std::vector<double>& x, const ParamBox<K>& box) {
  std::array<double, K> out{};
  for (int i = 0; i < K; ++i) {
    const double xi = x[static_cast<std::size_t>(i)];
    out[i] = std::clamp(std::isnan(xi) ? box.start_default[i] : xi, box.lo[i], box.hi[i]);
  }
  return out;
}

// One Ceres solve over the box; `fixed` holds coordinates constant (Ceres' SubsetManifold).
template <class Law>
ceres::Solver::Summary solve_box(ceres::CostFunction& cost, std::array<double, Law::kParams>& x,
                                 const ParamBox<Law::kParams>& box, std::vector<int> fixed, double tolerance,
                                 int max_iterations) {
  for (int i : box.fixed)
    if (std::find(fixed.begin(), fixed.end(), i) == fixed.end()) fixed.push_back(i);
  std::sort(fixed.begin(), fixed.end());
  ceres::Problem::Options po;
  po.cost_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem problem(po);
  problem.AddResidualBlock(&cost, nullptr, x.data());
  if (!fixed.empty()) problem.SetManifold(x.data(), new ceres::SubsetManifold(Law::kParams, fixed));
  for (int i = 0; i < Law::kParams; ++i) {
    if (box.is_fixed(i)) continue;  // held by the manifold
    problem.SetParameterLowerBound(x.data(), i, box.lo[i]);
    problem.SetParameterUpperBound(x.data(), i, box.hi[i]);
  }
  ceres::Solver::Options o;
  o.linear_solver_type = ceres::DENSE_QR;
  o.max_num_iterations = max_iterations;
  o.function_tolerance = tolerance;
  o.parameter_tolerance = tolerance;
  o.gradient_tolerance = 1e-12;
  o.num_threads = 1;
  o.logging_type = ceres::SILENT;
  o.minimizer_progress_to_stdout = false;
  ceres::Solver::Summary summary;
  ceres::Solve(o, &problem, &summary);
  return summary;
}

// Gradient J^T r of the cost at x (single residual block).
template <class Law>
std::array<double, Law::kParams> cost_gradient(ceres::CostFunction& cost, const std::array<double, Law::kParams>& x) {
  const int m = cost.num_residuals();
  std::vector<double> r(static_cast<std::size_t>(m)), jac(static_cast<std::size_t>(m) * Law::kParams);
  const double* params[] = {x.data()};
  double* jacobians[] = {jac.data()};
  std::array<double, Law::kParams> g{};
  if (!cost.Evaluate(params, r.data(), jacobians)) {
    g.fill(std::numeric_limits<double>::quiet_NaN());
    return g;
  }
  for (int i = 0; i < m; ++i) {
    for (int p = 0; p < Law::kParams; ++p) g[p] += jac[static_cast<std::size_t>(i) * Law::kParams + p] * r[i];
  }
  return g;
}

// Ceres keeps bounds by projecting steps onto the box, which converges only linearly when the
// optimum has a parameter on a bound (OVRV's tau = 0 on real ACC data: hundreds of iterations).
// So: a loose solve finds the basin and the active bounds; a tight solve then holds the active
// coordinates fixed and converges fast in the others; if the gradient shows a fixed coordinate
// wants back into the box (not a true active bound), a final solve frees everything again.
constexpr int kBasinIterations = 15;  // enough to reach the basin and its active bounds

template <class Law>
StartOutcome solve_from(ceres::CostFunction* cost_ptr, const std::vector<double>& start,
                        const ParamBox<Law::kParams>& box, const CalibrationOptions& options) {
  const std::unique_ptr<ceres::CostFunction> cost(cost_ptr);
  auto x = clamp_to_bounds<Law::kParams>(start, box);
  StartOutcome out;
  out.start.assign(start.begin(), start.end());
  ceres::Solver::Summary s =
      solve_box<Law>(*cost, x, box, {}, std::max(options.tolerance, 1e-6),
                     std::min(options.max_iterations, kBasinIterations));
  out.iterations = static_cast<int>(s.iterations.size());
  if (s.IsSolutionUsable()) {
    std::vector<int> active;
    for (int i = 0; i < Law::kParams; ++i) {
      if (!box.is_fixed(i) && (x[i] <= box.lo[i] || x[i] >= box.hi[i])) active.push_back(i);
    }
    // An unconverged first phase with no active bound simply continues, tightly, in phase two.
    if (static_cast<int>(active.size() + box.fixed.size()) < Law::kParams) {
      s = solve_box<Law>(*cost, x, box, active, options.tolerance, options.max_iterations);
      out.iterations += static_cast<int>(s.iterations.size());
      if (!active.empty() && s.IsSolutionUsable()) {
        const auto g = cost_gradient<Law>(*cost, x);
        bool released = false;
        for (int i : active) {
          const double slack = 1e-9 * (1.0 + s.final_cost);
          // At a lower bound the cost must not fall when x_i grows (g_i >= 0); at an upper bound
          // the cost must not fall when x_i shrinks (g_i <= 0).
          if ((x[i] <= box.lo[i] && g[i] < -slack) || (x[i] >= box.hi[i] && g[i] > slack)) released = true;
        }
        if (released) {
          s = solve_box<Law>(*cost, x, box, {}, options.tolerance, options.max_iterations);
          out.iterations += static_cast<int>(s.iterations.size());
        }
      }
    }
  }
  out.params.assign(x.begin(), x.end());
  out.cost = s.final_cost;
  out.usable = s.IsSolutionUsable() && std::isfinite(s.final_cost);
  out.termination = s.message;
  return out;
}

std::vector<std::vector<double>> default_starts_of(const auto& law_starts) {
  std::vector<std::vector<double>> out;
  for (const auto& s : law_starts) out.emplace_back(s.begin(), s.end());
  return out;
}

template <class Law>
CalibrationResult calibrate_law(Objective objective, std::span<const CalibrationSpan> spans, int k,
                                const CalibrationOptions& options) {
  const auto t0 = std::chrono::steady_clock::now();
  if (spans.empty()) throw std::invalid_argument("calibrate: no rows to calibrate on");
  for (const CalibrationSpan& sp : spans) {
    if (sp.d == nullptr || sp.a_target == nullptr) throw std::invalid_argument("calibrate: span without data");
    if (sp.a_target->size() != sp.d->size()) throw std::invalid_argument("calibrate: a_target must have one value per row");
    if (sp.hi > sp.d->size() || sp.lo >= sp.hi) throw InputError(sp.d->source, 0, "", "calibration rows are out of range");
  }
  const std::string where = spans.size() == 1 ? spans[0].d->source : std::to_string(spans.size()) + " runs";
  std::vector<std::vector<double>> starts =
      options.starts.empty() ? default_starts_of(Law::starts()) : options.starts;
  for (const auto& s : starts) {
    if (s.size() != static_cast<std::size_t>(Law::kParams)) {
      throw InputError(std::string(Law::kKind) + " calibration: a starting point needs " +
                       std::to_string(Law::kParams) + " values");
    }
  }

  const ParamBox<Law::kParams> box = param_box<Law>(spans, k);
  CalibrationResult result;
  result.kind = Law::kKind;
  result.bounds = box.to_json(Law::kNames);
  result.objective = objective;
  for (const char* n : Law::kNames) result.names.emplace_back(n);

  // The accel problem: also the trajectory objective's pre-fit.
  AccelResidual<Law> accel;
  for (const CalibrationSpan& sp : spans) {
    const Trajectory& d = *sp.d;
    for (std::size_t t = sp.lo; t + static_cast<std::size_t>(k) < sp.hi; ++t) {
      if (!std::isfinite((*sp.a_target)[t])) continue;
      accel.s.push_back(d.s[t]);
      accel.v.push_back(d.v[t]);
      accel.vl.push_back(d.vl[t]);
      accel.a.push_back((*sp.a_target)[t]);
    }
  }
  if (accel.s.size() < static_cast<std::size_t>(Law::kParams)) {
    throw InputError(where, 0, "",
                     "only " + std::to_string(accel.s.size()) + " rows with a target acceleration: too few to calibrate " +
                         Law::kKind);
  }
  auto run_accel = [&](const std::vector<double>& start) {
    auto* cost = new ceres::AutoDiffCostFunction<AccelResidual<Law>, ceres::DYNAMIC, Law::kParams>(
        new AccelResidual<Law>(accel), static_cast<int>(accel.s.size()));
    return solve_from<Law>(cost, start, box, options);
  };

  std::vector<StartOutcome> outcomes;
  if (objective == Objective::kAccel) {
    result.residuals = accel.s.size();
    for (const auto& s : starts) outcomes.push_back(run_accel(s));
  } else {
    TrajectoryResidual<Law> trajectory{{}, options.integrator};
    for (const CalibrationSpan& sp : spans) {
      const RolloutSpan span{sp.lo, sp.hi, options.warmup, 1};
      if (sp.hi - sp.lo < static_cast<std::size_t>(options.warmup) + 1) {
        throw InputError(sp.d->source, 0, "",
                         "rows " + std::to_string(sp.lo) + ".." + std::to_string(sp.hi) +
                             " are too few for a trajectory calibration (" + std::to_string(options.warmup) +
                             " rows of true history plus one step)");
      }
      check_rollout_span(*sp.d, span);
      trajectory.spans.emplace_back(sp.d, span);
      result.residuals += sp.hi - sp.lo - static_cast<std::size_t>(options.warmup);
    }
    if (options.start_from_accel_fit) {
      // The best accel fit over all starts, then used as one more trajectory start.
      StartOutcome best_accel;
      best_accel.cost = std::numeric_limits<double>::infinity();
      for (const auto& s : starts) {
        StartOutcome o = run_accel(s);
        result.iterations += o.iterations;
        if (o.usable && o.cost < best_accel.cost) best_accel = o;
      }
      if (best_accel.usable) starts.push_back(best_accel.params);
    }
    for (const auto& s : starts) {
      auto* cost = new ceres::AutoDiffCostFunction<TrajectoryResidual<Law>, ceres::DYNAMIC, Law::kParams>(
          new TrajectoryResidual<Law>(trajectory), static_cast<int>(result.residuals));
      outcomes.push_back(solve_from<Law>(cost, s, box, options));
    }
  }

  const StartOutcome* best = nullptr;
  for (const auto& o : outcomes) {
    result.iterations += o.iterations;
    if (o.usable && (best == nullptr || o.cost < best->cost)) best = &o;
  }
  if (best == nullptr) {
    throw InputError(where, 0, "",
                     std::string("no starting point gave a usable ") + Law::kKind + " " + to_string(objective) +
                         " calibration (the data may not be car following)");
  }
  result.params = best->params;
  result.cost = best->cost;
  result.rmse = std::sqrt(2.0 * best->cost / static_cast<double>(result.residuals));
  result.model = Law::make(result.params.data());
  result.starts = std::move(outcomes);
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return result;
}

}  // namespace

Objective parse_objective(const std::string& name) {
  if (name == "accel") return Objective::kAccel;
  if (name == "trajectory") return Objective::kTrajectory;
  throw InputError("objective '" + name +
                   "' is not known: use 'accel' (one-step acceleration) or 'trajectory' (closed-loop spacing)");
}

std::string to_string(Objective objective) { return objective == Objective::kAccel ? "accel" : "trajectory"; }

const std::vector<std::string>& physical_model_kinds() {
  static const std::vector<std::string> kinds{OvrvLaw::kKind, IdmLaw::kKind, GippsLaw::kKind, AccLaw::kKind};
  return kinds;
}

CalibrationResult calibrate(const std::string& kind, Objective objective, std::span<const CalibrationSpan> spans, int k,
                            const CalibrationOptions& options) {
  if (kind == OvrvLaw::kKind) return calibrate_law<OvrvLaw>(objective, spans, k, options);
  if (kind == IdmLaw::kKind) return calibrate_law<IdmLaw>(objective, spans, k, options);
  if (kind == GippsLaw::kKind) return calibrate_law<GippsLaw>(objective, spans, k, options);
  if (kind == AccLaw::kKind) return calibrate_law<AccLaw>(objective, spans, k, options);
  throw InputError("model '" + kind + "' cannot be calibrated: use ovrv, idm, gipps or acc");
}

CalibrationResult calibrate(const std::string& kind, Objective objective, const Runs& runs,
                            const CalibrationOptions& options) {
  std::vector<CalibrationSpan> spans;
  for (const RowSpan& sp : runs.split.train) spans.push_back({&runs.file(sp), &runs.accel[sp.file], sp.lo, sp.hi});
  return calibrate(kind, objective, spans, runs.k, options);
}

CalibrationResult calibrate(const std::string& kind, Objective objective, const Trajectory& d,
                            const std::vector<double>& a_target, int k, std::size_t lo, std::size_t hi,
                            const CalibrationOptions& options) {
  const CalibrationSpan span{&d, &a_target, lo, hi};
  return calibrate(kind, objective, std::span<const CalibrationSpan>(&span, 1), k, options);
}

nlohmann::json CalibrationResult::to_json() const {
  nlohmann::json p = nlohmann::json::object();
  for (std::size_t i = 0; i < names.size(); ++i) p[names[i]] = params[i];
  nlohmann::json st = nlohmann::json::array();
  for (const auto& o : starts) {
    st.push_back({{"start", o.start},
                  {"params", o.params},
                  {"cost", o.cost},
                  {"iterations", o.iterations},
                  {"usable", o.usable},
                  {"termination", o.termination}});
  }
  return {{"model", kind},
          {"objective", racer::to_string(objective)},
          {"params", p},
          {"bounds", bounds},
          {"cost", cost},
          {"rmse", rmse},
          {"rmse_unit", objective == Objective::kAccel ? "m/s^2" : "m"},
          {"residuals", residuals},
          {"iterations", iterations},
          {"seconds", seconds},
          {"starts", st}};
}

}  // namespace racer
