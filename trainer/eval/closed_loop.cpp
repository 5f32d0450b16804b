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
  const EnvelopePolicy* policy = options.envelope ? &*options.envelope : nullptr;
  if (policy) {
    out.envelope_policy = true;
    out.envelope = policy->envelope();
  }
  auto accel = [&](std::span<const CfState> window) {
    if (!policy) return vehicle.step(window);
    fed.assign(window.begin(), window.end());
    policy->feed(fed);
    const CfState& now = window.back();
    if (fed.back().s != now.s || fed.back().v != now.v || fed.back().r() != now.r()) ++out.envelope_clamped;
    if (policy->hands_over(now)) ++out.envelope_handover;
    return vehicle.step(fed);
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

double one_step_accel_rmse(const CarFollowingModel& model, const Trajectory& d, const std::vector<double>& a_target,
                           std::size_t lo, std::size_t hi, int k, int window) {
  const int h = model.history_length();
  if (window < h) throw std::invalid_argument("one_step_accel_rmse: window shorter than the model's history");
  const std::vector<std::size_t> ends = window_ends(a_target, lo, hi, window, k);
  if (ends.empty()) return kNaN;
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
  return rmse_finite(pred, truth);
}

SplitMetrics evaluate_split(const CarFollowingModel& model, const Trajectory& d, const std::vector<double>& a_target,
                            int k, const std::string& split, std::size_t lo, std::size_t hi,
                            const ClosedLoopOptions& options) {
  SplitMetrics m;
  m.split = split;
  m.lo = lo;
  m.hi = hi;
  m.one_step_accel_rmse = one_step_accel_rmse(model, d, a_target, lo, hi, k, warmup_for(model, options));
  m.closed_loop = closed_loop(model, d, a_target, lo, hi, options);
  return m;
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
