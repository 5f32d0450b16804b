#include "eval/closed_loop.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "common/error.h"
#include "data/dataset.h"
#include "eval/rollout.h"

namespace racer {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

int warmup_for(const CarFollowingModel& model, const ClosedLoopOptions& o) {
  return std::max(o.min_warmup, model.history_length());
}

nlohmann::json number_or_null(double x) { return std::isfinite(x) ? nlohmann::json(x) : nlohmann::json(nullptr); }

}  // namespace

namespace {
std::size_t finite_pairs(std::span<const double> x, std::span<const double> y) {
  std::size_t n = 0;
  for (std::size_t i = 0; i < std::min(x.size(), y.size()); ++i) n += std::isfinite(x[i]) && std::isfinite(y[i]);
  return n;
}
}  // namespace

double RecurrentVehicle::step(std::span<const CfState> window) {
  if (!model_.recurrent()) return model_.acceleration(window);
  double* state = state_.data();
  if (!started_) {
    model_.start_states(window, std::span<double* const>(&state, 1));
    started_ = true;
  }
  const std::span<const CfState> current(&window.back(), 1);
  const double* read = state;
  double a = 0.0;
  model_.step_accelerations(current, std::span<const double* const>(&read, 1), std::span<double>(&a, 1));
  model_.advance_states(current, std::span<double* const>(&state, 1));
  return a;
}

double rmse_finite(std::span<const double> x, std::span<const double> y) {
  double sum = 0.0;
  std::size_t n = 0;
  for (std::size_t i = 0; i < std::min(x.size(), y.size()); ++i) {
    if (!std::isfinite(x[i]) || !std::isfinite(y[i])) continue;
    const double e = x[i] - y[i];
    sum += e * e;
    ++n;
  }
  return n == 0 ? kNaN : std::sqrt(sum / static_cast<double>(n));
}

ClosedLoopResult closed_loop(const CarFollowingModel& model, const Trajectory& d, std::span<const double> a_target,
                             std::size_t lo, std::size_t hi, const ClosedLoopOptions& options) {
  RolloutSpan span{lo, hi, warmup_for(model, options), model.history_length()};
  if (span.history < 1) throw std::invalid_argument("closed_loop: model history_length() < 1");
  if (hi > d.size() || lo >= hi || hi - lo < static_cast<std::size_t>(span.warmup) + 1) {
    throw InputError(d.source, 0, "",
                     "rows [" + std::to_string(lo) + ", " + std::to_string(hi) + ") are too few for a closed loop: " +
                         "it needs " + std::to_string(span.warmup) + " rows of true history plus at least one step");
  }
  if (a_target.size() != d.size()) throw std::invalid_argument("closed_loop: a_target must have one value per row");

  const std::size_t m = hi - lo;
  const auto w = static_cast<std::size_t>(span.warmup);
  std::vector<double> a_sim(m, kNaN);
  ClosedLoopResult out;
  out.warmup = span.warmup;
  out.integrator = to_string(options.integrator);
  std::vector<CfState> states, fed;
  RecurrentVehicle vehicle(model);  // a window model: its acceleration(); a streaming one carries its state
  // A model defined everywhere (a law, a blend with its physics) is fed the true state, as the SUMO
  // controller feeds it: its physics answers where its data ends (car_following_model.h).
  const EnvelopePolicy* policy = options.envelope && !model.defined_everywhere() ? &*options.envelope : nullptr;
  out.envelope_not_needed = options.envelope && !policy;
  if (policy) {
    out.envelope_policy = true;
    out.envelope = policy->envelope();
  }
  auto model_accel = [&](std::span<const CfState> window) {
    if (!policy) return vehicle.step(window);
    fed.assign(window.begin(), window.end());
    policy->feed(fed);
    const CfState& now = window.back();
    if (fed.back().s != now.s || fed.back().v != now.v || fed.back().r() != now.r()) ++out.envelope_clamped;
    if (policy->hands_over(now)) ++out.envelope_handover;
    return vehicle.step(fed);
  };
  auto accel = [&](std::span<const CfState> window) {
    const double a = model_accel(window);
    if (!options.set_speed) return a;
    return follow_under_set_speed(*options.set_speed, a, window.back().s, window.back().v).a;
  };
  rollout<double>(
      d, span, options.integrator, options.clamp_v, states, accel,
      [&](std::size_t j, double a, bool finite, const std::vector<CfState>& st) {
        a_sim[j] = a;
        if (!finite) ++out.nonfinite_accel;
        if (!out.crash && st[j + 1].s <= 0.0) {
          out.crash = true;
          out.crash_time_s = d.t[lo + j + 1];
        }
      });

  // Indexing exactly as the reference: accelerations at steps j = w-1 .. m-2 against a[lo + j];
  // speed and spacing at the simulated rows w .. m-1.
  out.steps = m - w;
  std::vector<double> a_true(a_target.begin() + static_cast<std::ptrdiff_t>(lo),
                             a_target.begin() + static_cast<std::ptrdiff_t>(hi));
  out.accel_rmse = rmse_finite(std::span(a_sim).subspan(w - 1, m - w), std::span(a_true).subspan(w - 1, m - w));
  out.accel_points = finite_pairs(std::span(a_sim).subspan(w - 1, m - w), std::span(a_true).subspan(w - 1, m - w));
  std::vector<double> s_sim(m - w), v_sim(m - w);
  for (std::size_t j = w; j < m; ++j) {
    s_sim[j - w] = states[j].s;
    v_sim[j - w] = states[j].v;
  }
  const std::span<const double> s_true(d.s.data() + lo + w, m - w), v_true(d.v.data() + lo + w, m - w);
  out.spacing_rmse = rmse_finite(s_sim, s_true);
  out.speed_rmse = rmse_finite(v_sim, v_true);
  out.min_spacing = *std::min_element(s_sim.begin(), s_sim.end());

  if (options.keep_trace) {
    out.trace.reserve(m);
    for (std::size_t j = 0; j < m; ++j) {
      out.trace.push_back({d.t[lo + j], states[j].s, states[j].v, a_sim[j], d.s[lo + j], d.v[lo + j], a_true[j],
                           d.vl[lo + j]});
    }
  }
  return out;
}

namespace {
struct OneStep {
  double rmse = kNaN;
  std::size_t points = 0;
};
OneStep one_step(const CarFollowingModel& model, const Trajectory& d, const std::vector<double>& a_target,
                 std::size_t lo, std::size_t hi, int k, int window) {
  const int h = model.history_length();
  if (window < h) throw std::invalid_argument("one_step_accel_rmse: window shorter than the model's history");
  const std::vector<std::size_t> ends = window_ends(a_target, lo, hi, window, k);
  if (ends.empty()) return {};
  std::vector<CfState> states(d.size());
  for (std::size_t i = 0; i < d.size(); ++i) states[i] = {d.s[i], d.v[i], d.vl[i]};
  std::vector<double> pred(ends.size()), truth(ends.size());
  auto window_at = [&](std::size_t t) {
    return std::span<const CfState>(states.data() + t + 1 - static_cast<std::size_t>(h), static_cast<std::size_t>(h));
  };
  if (model.recurrent()) {
    RecurrentVehicle vehicle(model);
    std::size_t i = 0;
    for (std::size_t t = ends.front(); t <= ends.back(); ++t) {
      const double a = vehicle.step(window_at(t));
      if (t == ends[i]) pred[i++] = a;
    }
  } else {
    for (std::size_t i = 0; i < ends.size(); ++i) pred[i] = model.acceleration(window_at(ends[i]));
  }
  for (std::size_t i = 0; i < ends.size(); ++i) truth[i] = a_target[ends[i]];
  return {rmse_finite(pred, truth), finite_pairs(pred, truth)};
}
}  // namespace

double one_step_accel_rmse(const CarFollowingModel& model, const Trajectory& d, const std::vector<double>& a_target,
                           std::size_t lo, std::size_t hi, int k, int window) {
  return one_step(model, d, a_target, lo, hi, k, window).rmse;
}

SplitMetrics evaluate_split(const CarFollowingModel& model, const Trajectory& d, const std::vector<double>& a_target,
                            int k, const std::string& split, std::size_t lo, std::size_t hi,
                            const ClosedLoopOptions& options) {
  SplitMetrics m;
  m.split = split;
  m.source = d.source;
  m.lo = lo;
  m.hi = hi;
  const OneStep os = one_step(model, d, a_target, lo, hi, k, warmup_for(model, options));
  m.one_step_accel_rmse = os.rmse;
  m.one_step_points = os.points;
  m.closed_loop = closed_loop(model, d, a_target, lo, hi, options);
  return m;
}

SplitMetrics pool_metrics(const std::vector<SplitMetrics>& per_span, const std::string& split) {
  SplitMetrics p;
  p.split = split;
  if (per_span.empty()) return p;
  if (per_span.size() == 1) {  // its own figures, bit for bit (no sqrt of a square)
    p = per_span[0];
    p.split = split;
    p.closed_loop.trace.clear();
    return p;
  }
  // sqrt(sum_i n_i rmse_i^2 / sum_i n_i) over the spans with points: the RMSE over all points.
  struct Pool {
    double sq = 0;
    std::size_t n = 0;
    void add(double rmse, std::size_t points) {
      if (points == 0 || !std::isfinite(rmse)) return;
      sq += rmse * rmse * static_cast<double>(points);
      n += points;
    }
    double value() const { return n == 0 ? kNaN : std::sqrt(sq / static_cast<double>(n)); }
  } one, acc, spd, spc;
  ClosedLoopResult& cl = p.closed_loop;
  cl.min_spacing = std::numeric_limits<double>::infinity();
  for (const SplitMetrics& m : per_span) {
    const ClosedLoopResult& c = m.closed_loop;
    one.add(m.one_step_accel_rmse, m.one_step_points);
    acc.add(c.accel_rmse, c.accel_points);
    spd.add(c.speed_rmse, c.steps);
    spc.add(c.spacing_rmse, c.steps);
    if (c.crash && !cl.crash) {
      cl.crash = true;
      cl.crash_time_s = c.crash_time_s;
    }
    if (c.min_spacing < cl.min_spacing) cl.min_spacing = c.min_spacing;
    cl.steps += c.steps;
    cl.accel_points += c.accel_points;
    cl.nonfinite_accel += c.nonfinite_accel;
    cl.warmup = c.warmup;
    cl.integrator = c.integrator;
    // One policy for every span (the same options), so its envelope and the counts pool.
    cl.envelope_policy = c.envelope_policy;
    cl.envelope_not_needed = c.envelope_not_needed;
    cl.envelope = c.envelope;
    cl.envelope_clamped += c.envelope_clamped;
    cl.envelope_handover += c.envelope_handover;
  }
  p.one_step_accel_rmse = one.value();
  p.one_step_points = one.n;
  cl.accel_rmse = acc.value();
  cl.speed_rmse = spd.value();
  cl.spacing_rmse = spc.value();
  if (!std::isfinite(cl.min_spacing)) cl.min_spacing = kNaN;
  return p;
}

SpansMetrics evaluate_spans(const CarFollowingModel& model, const Runs& runs, const std::vector<RowSpan>& spans,
                            const std::string& split, const ClosedLoopOptions& options) {
  SpansMetrics out;
  for (const RowSpan& sp : spans) {
    out.per_span.push_back(
        evaluate_split(model, runs.file(sp), runs.accel[sp.file], runs.k, split, sp.lo, sp.hi, options));
  }
  out.pooled = pool_metrics(out.per_span, split);
  return out;
}

ClosedLoopResult closed_loop_spans(const CarFollowingModel& model, const Runs& runs, const std::vector<RowSpan>& spans,
                                   const ClosedLoopOptions& options) {
  std::vector<SplitMetrics> per_span;
  for (const RowSpan& sp : spans) {
    SplitMetrics m;
    m.closed_loop = closed_loop(model, runs.file(sp), runs.accel[sp.file], sp.lo, sp.hi, options);
    per_span.push_back(std::move(m));
  }
  return pool_metrics(per_span, "").closed_loop;
}

double one_step_accel_rmse(const CarFollowingModel& model, const Runs& runs, const std::vector<RowSpan>& spans,
                           int window) {
  std::vector<SplitMetrics> per_span;
  for (const RowSpan& sp : spans) {
    const OneStep os = one_step(model, runs.file(sp), runs.accel[sp.file], sp.lo, sp.hi, runs.k, window);
    SplitMetrics m;
    m.one_step_accel_rmse = os.rmse;
    m.one_step_points = os.points;
    per_span.push_back(std::move(m));
  }
  return pool_metrics(per_span, "").one_step_accel_rmse;
}

nlohmann::json to_json(const ClosedLoopResult& r) {
  nlohmann::json j{{"cl_accel_rmse", number_or_null(r.accel_rmse)},
          {"cl_speed_rmse", number_or_null(r.speed_rmse)},
          {"cl_spacing_rmse", number_or_null(r.spacing_rmse)},
          {"crash", r.crash},
          {"crash_time_s", number_or_null(r.crash_time_s)},
          {"cl_min_spacing", number_or_null(r.min_spacing)},
          {"cl_steps", r.steps},
          {"nonfinite_accel_steps", r.nonfinite_accel},
          {"warmup_rows", r.warmup},
          {"integrator", r.integrator}};
  if (r.envelope_not_needed) j["envelope_policy"] = "not applied: the model is defined everywhere (fed the true state)";
  if (r.envelope_policy) {
    j["envelope"] = r.envelope.to_json();
    j["envelope_clamped_steps"] = r.envelope_clamped;
    j["envelope_handover_steps"] = r.envelope_handover;
  }
  return j;
}

nlohmann::json to_json(const SplitMetrics& m) {
  nlohmann::json j = to_json(m.closed_loop);
  j["split"] = m.split;
  if (!m.source.empty()) j["source"] = m.source;
  j["rows"] = {m.lo, m.hi};
  j["onestep_accel_rmse"] = number_or_null(m.one_step_accel_rmse);
  return j;
}

std::string trace_csv(const std::vector<TraceRow>& trace) {
  std::string out =
      "time_s,spacing_m,speed_mps,accel_mps2,true_spacing_m,true_speed_mps,true_accel_mps2,lead_speed_mps\n";
  char buf[64];
  auto field = [&](double x, bool last) {
    if (std::isfinite(x)) {
      std::snprintf(buf, sizeof buf, "%.10g", x);
      out += buf;
    }
    out += last ? '\n' : ',';
  };
  for (const TraceRow& r : trace) {
    field(r.t, false);
    field(r.s, false);
    field(r.v, false);
    field(r.a, false);
    field(r.true_s, false);
    field(r.true_v, false);
    field(r.true_a, false);
    field(r.vl, true);
  }
  return out;
}

}  // namespace racer
