#pragma once
// The blend of a learned model with its car's physics (runtime/support_blend.h), fitted on the rows
// the model is trained on: the car's ACC law calibrated with Ceres (the trajectory objective, on the
// train rows, under the plausibility bounds of calibrate/physical_laws.h) unless one is given, and
// the support of those same rows in (v, z).
#include <optional>

#include <nlohmann/json.hpp>

#include "data/dataset.h"
#include "eval/envelope.h"
#include "runtime/support_blend.h"

namespace racer {

struct SupportFitOptions {
  double band = 1.0;                 // B, m/s^2
  SupportGridSpec grid;              // cells and min_count
  std::optional<AccParams> physics;  // given: not calibrated again (compare calibrates once per car)
};

// The car's ACC law as every learned model uses it (the blend's physics, PINN's target, racer-phys's
// head): Ceres, the trajectory objective, the train rows, the plausibility bounds; and the record of
// that fit (objective, train RMSE, bounds, seconds, params).
struct AccLawFit {
  AccParams params;
  nlohmann::json record;
};
AccLawFit fit_acc_law(const Runs& runs);

struct SupportFit {
  SupportBlend blend;
  nlohmann::json record;  // for meta.training.blend: the physics' calibration, the support's size
};

// `envelope` is the box the learned part's inputs are clamped into (its training envelope).
// `fit`: the car's law already fitted on these runs (its record is kept); null: options.physics, or
// a calibration here.
SupportFit fit_support_blend(const Runs& runs, const Envelope& envelope, const SupportFitOptions& options,
                             const AccLawFit* fit = nullptr);

}  // namespace racer
