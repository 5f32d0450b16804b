#pragma once
// Calibration of the physical models (OVRV, IDM, Gipps, the ACC law) with Ceres, two objectives:
//   accel       the paper's one-step objective: least squares of predicted minus target
//               acceleration over the rows with a defined target;
//   trajectory  Punzo & Montanino's recommendation: least squares of the spacing error of ONE
//               closed-loop rollout over the rows (eval/rollout.h, the evaluator's own code, run
//               with Jets so Ceres differentiates through the whole simulation).
// Both use the parameter bounds and multi-start of calibrate/physical_laws.h and keep the start
// with the lowest final cost.
#include <cstddef>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "data/dataset.h"
#include "data/trajectory.h"
#include "eval/integrator.h"
#include "models/car_following_model.h"

namespace racer {

enum class Objective { kAccel, kTrajectory };
Objective parse_objective(const std::string& name);  // "accel" | "trajectory"; InputError otherwise
std::string to_string(Objective objective);

// "ovrv", "idm", "gipps", "acc": the kinds calibrate() knows.
const std::vector<std::string>& physical_model_kinds();

struct CalibrationOptions {
  Integrator integrator = Integrator::kPaperEuler;  // trajectory objective only
  int warmup = 10;            // true history rows before the rollout (the evaluator's protocol)
  int max_iterations = 200;   // per start
  // Ceres' relative cost-change and parameter-step tolerances. 1e-10 recovers the parameters of
  // a law from its own data (tests/calibrate) while keeping the solve fast where the optimum sits
  // on a bound (Ceres projects onto bounds, so convergence there is only linear).
  double tolerance = 1e-10;
  // Starting points (each a full parameter vector in physical_laws.h order); empty = the model's
  // defaults. They are clamped into the bounds.
  std::vector<std::vector<double>> starts;
  // Trajectory objective: also start from the accel-objective solution (fitted first, and timed
  // with the rest). It is usually the best start: near the answer, in the right basin.
  bool start_from_accel_fit = true;
};

struct StartOutcome {
  std::vector<double> start;
  std::vector<double> params;
  double cost = 0.0;  // Ceres' 0.5 * sum of squared residuals
  int iterations = 0;
  bool usable = false;
  std::string termination;  // Ceres' message, for the record
};

struct CalibrationResult {
  std::string kind;
  Objective objective = Objective::kAccel;
  std::vector<std::string> names;
  std::vector<double> params;
  nlohmann::json bounds;       // the box searched: name -> [lo, hi] or {"fixed": value}
  double cost = 0.0;           // best final cost, 0.5 * sum r^2
  double rmse = 0.0;           // sqrt(2 cost / residuals): m/s^2 (accel) or m (trajectory)
  std::size_t residuals = 0;
  int iterations = 0;          // summed over all starts (and the accel pre-fit)
  double seconds = 0.0;        // wall time of the whole calibration
  std::vector<StartOutcome> starts;
  std::shared_ptr<const CarFollowingModel> model;  // built from params

  nlohmann::json to_json() const;
};

// One stretch of rows to calibrate on: rows [lo, hi) of *d, whose target acceleration (one value
// per row of *d, NaN where undefined) is *a_target.
struct CalibrationSpan {
  const Trajectory* d = nullptr;
  const std::vector<double>* a_target = nullptr;
  std::size_t lo = 0, hi = 0;
};

// Calibrates `kind` on several stretches at once (several runs of one car): the accel objective
// over the rows of all of them, the trajectory objective over one closed loop per stretch, each
// from its own true initial state (a rollout never runs from one file into the next).
CalibrationResult calibrate(const std::string& kind, Objective objective, std::span<const CalibrationSpan> spans, int k,
                            const CalibrationOptions& options = {});
// On the train rows of every file of `runs`.
CalibrationResult calibrate(const std::string& kind, Objective objective, const Runs& runs,
                            const CalibrationOptions& options = {});

// Calibrates `kind` on rows [lo, hi) of d. a_target holds the target acceleration of every row of
// d (NaN where undefined) and k the target interval in rows: the accel objective uses rows t in
// [lo, hi - k) with a finite target, as the reference does. Throws InputError for an unknown kind
// or too few rows, and if no start gives a usable solution.
CalibrationResult calibrate(const std::string& kind, Objective objective, const Trajectory& d,
                            const std::vector<double>& a_target, int k, std::size_t lo, std::size_t hi,
                            const CalibrationOptions& options = {});

}  // namespace racer
