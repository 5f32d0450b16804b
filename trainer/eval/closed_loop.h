#pragma once
// The closed-loop evaluator (paper §6.1) and the one-step (teacher-forced) error: how a model does
// as the controller of the follower, with the split and protocol of the PyTorch reference
// (../shared/reference/README.md), so numbers compare one to one with it.
#include <cstddef>
#include <limits>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "data/dataset.h"
#include "data/trajectory.h"
#include "eval/envelope.h"
#include "eval/integrator.h"
#include "eval/set_speed.h"
#include "models/car_following_model.h"

namespace racer {

struct ClosedLoopOptions {
  Integrator integrator = Integrator::kPaperEuler;
  int min_warmup = 10;    // true history rows; the warm-up is max(min_warmup, history_length())
  bool clamp_v = true;    // v >= 0, as the reference does
  bool keep_trace = false;
  // The SUMO controller's envelope policy (eval/envelope.h): the model reads its window fed
  // through it. Off by default (the paper's protocol). Offline nothing can take over, so the
  // steps where SUMO's driver layer would hand the vehicle over are counted, not acted on.
  std::optional<EnvelopePolicy> envelope;
  // The SUMO controller's set-speed rule (eval/set_speed.h): the model's command capped by it and
  // faded into it near the look-ahead, as racer-sumo drives a car on a road with a speed limit. Off
  // by default (a test track has no road speed; the paper's protocol).
  std::optional<SetSpeedControl> set_speed;
};

// One row of the per-step trace, for plots. Simulated a is NaN where nothing was simulated (the
// warm-up rows and the last row, whose acceleration would act after the data ends).
struct TraceRow {
  double t, s, v, a, true_s, true_v, true_a, vl;
};

struct ClosedLoopResult {
  double accel_rmse = std::numeric_limits<double>::quiet_NaN();    // applied a vs target a, per step
  double speed_rmse = std::numeric_limits<double>::quiet_NaN();    // over the simulated rows
  double spacing_rmse = std::numeric_limits<double>::quiet_NaN();  // over the simulated rows
  bool crash = false;                                              // any simulated s <= 0
  double crash_time_s = std::numeric_limits<double>::quiet_NaN();  // time of the first one
  double min_spacing = std::numeric_limits<double>::quiet_NaN();   // over the simulated rows
  std::size_t steps = 0;
  std::size_t accel_points = 0;     // the steps with a target acceleration (what accel_rmse is over)
  std::size_t nonfinite_accel = 0;  // steps where the model returned NaN/inf (applied as 0)
  int warmup = 0;
  std::string integrator;
  // options.envelope was set for a model defined everywhere: not applied, the true state was fed.
  bool envelope_not_needed = false;
  bool envelope_policy = false;       // options.envelope was set and applied; then:
  std::size_t envelope_clamped = 0;   // model calls whose current state the policy moved
  std::size_t envelope_handover = 0;  // model calls whose current state asks for a hand-over
  Envelope envelope;
  std::vector<TraceRow> trace;  // filled when keep_trace
};

// One vehicle's recurrent model state driven step by step, exactly as the SUMO controller drives
// each of its vehicles (sumo_cf/control/controller.h): the first step starts the state from its
// window (CarFollowingModel::start_states, the warm-up rows), every step then reads the current
// state (the window's last row) with step_accelerations and advances past it. For a model without
// a state, step() is acceleration(window).
class RecurrentVehicle {
 public:
  explicit RecurrentVehicle(const CarFollowingModel& model) : model_(model), state_(model.recurrent_size()) {}
  double step(std::span<const CfState> window);
  void restart() { started_ = false; }  // the next step starts the state from its window again

 private:
  const CarFollowingModel& model_;
  std::vector<double> state_;
  bool started_ = false;
};

// Closed loop on rows [lo, hi); a_target is the target acceleration of every row of d (NaN where
// undefined; those steps do not count in accel_rmse). Throws InputError if [lo, hi) is too short
// for the warm-up plus one step.
ClosedLoopResult closed_loop(const CarFollowingModel& model, const Trajectory& d, std::span<const double> a_target,
                             std::size_t lo, std::size_t hi, const ClosedLoopOptions& options = {});

// One-step RMSE: the model reads the TRUE history at each window end t of
// window_ends(a, lo, hi, window, k) (dataset.h) and is compared with a[t]. window =
// max(10, history_length()) matches the reference's test windows. A recurrent model reads it as a
// stream: its state starts from the window ending at the first end and then advances through
// every true row up to the last end (teacher forcing), as it would while driving.
double one_step_accel_rmse(const CarFollowingModel& model, const Trajectory& d, const std::vector<double>& a_target,
                           std::size_t lo, std::size_t hi, int k, int window);
// The same over several spans (each read on its own, a recurrent model's state started afresh in
// each): the RMSE over the windows of all spans together.
double one_step_accel_rmse(const CarFollowingModel& model, const Runs& runs, const std::vector<RowSpan>& spans,
                           int window);

// Both measures on one split: what calibrate and evaluate report per split.
struct SplitMetrics {
  std::string split;  // "train" | "val" | "test"
  std::string source;  // the file (d.source); empty for pooled figures
  std::size_t lo = 0, hi = 0;
  double one_step_accel_rmse = std::numeric_limits<double>::quiet_NaN();
  std::size_t one_step_points = 0;  // the windows one_step_accel_rmse is over
  ClosedLoopResult closed_loop;
};
SplitMetrics evaluate_split(const CarFollowingModel& model, const Trajectory& d, const std::vector<double>& a_target,
                            int k, const std::string& split, std::size_t lo, std::size_t hi,
                            const ClosedLoopOptions& options = {});

// Several runs: one closed loop per span, each from its own true initial state (a run's closed loop
// never continues into the next file), and the figures of all spans pooled.
struct SpansMetrics {
  std::vector<SplitMetrics> per_span;  // in span order
  // Every RMSE over the points of all spans together (sqrt of the point-weighted mean square), a
  // crash if any span crashed (crash_time_s: the first span's that did), the smallest spacing, the
  // summed steps. lo = hi = 0, source empty. Trace not kept. With one span: that span's figures.
  SplitMetrics pooled;
};
SpansMetrics evaluate_spans(const CarFollowingModel& model, const Runs& runs, const std::vector<RowSpan>& spans,
                            const std::string& split, const ClosedLoopOptions& options = {});
// The pooling alone (also for closed loops run elsewhere, e.g. the closed-loop model selection).
SplitMetrics pool_metrics(const std::vector<SplitMetrics>& per_span, const std::string& split);
// The closed loop of every span, pooled as evaluate_spans does (no one-step error): the closed-loop
// validation score of model selection.
ClosedLoopResult closed_loop_spans(const CarFollowingModel& model, const Runs& runs, const std::vector<RowSpan>& spans,
                                   const ClosedLoopOptions& options = {});

// Root mean square of x - y over the pairs where both are finite (NaN if there are none): the
// reference's rmse().
double rmse_finite(std::span<const double> x, std::span<const double> y);

nlohmann::json to_json(const ClosedLoopResult& r);  // without the trace; crash_time_s null if none
nlohmann::json to_json(const SplitMetrics& m);

// The trace as CSV: time_s,spacing_m,speed_mps,accel_mps2,true_spacing_m,true_speed_mps,
// true_accel_mps2,lead_speed_mps; undefined values are empty fields.
std::string trace_csv(const std::vector<TraceRow>& trace);

}  // namespace racer
