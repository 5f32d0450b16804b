#include "train/support_fit.h"

#include "calibrate/calibrate.h"
#include "calibrate/physical_laws.h"
#include "common/error.h"

namespace racer {

AccLawFit fit_acc_law(const Runs& runs) {
  const CalibrationResult cal = calibrate("acc", Objective::kTrajectory, runs);
  AccLawFit fit;
  fit.params = AccLaw::params(cal.params.data());
  fit.record = {{"objective", "trajectory"}, {"train_rmse_m", cal.rmse}, {"bounds", cal.bounds},
                {"seconds", cal.seconds}, {"params", acc_params_to_json(fit.params)}};
  return fit;
}

SupportFit fit_support_blend(const Runs& runs, const Envelope& envelope, const SupportFitOptions& options,
                             const AccLawFit* fit) {
  if (!(std::isfinite(options.band) && options.band > 0)) throw InputError("", 0, "--band", "must be a positive number of m/s^2");
  SupportFit out;
  nlohmann::json physics_record;
  if (fit) {
    out.blend.physics = fit->params;
    physics_record = fit->record;
  } else if (options.physics) {
    out.blend.physics = *options.physics;
    physics_record = {{"given", true}};
  } else {
    const AccLawFit here = fit_acc_law(runs);
    out.blend.physics = here.params;
    physics_record = here.record;
  }
  out.blend.band = options.band;
  out.blend.envelope = envelope;
  std::vector<double> v, z;
  for (const RowSpan& sp : runs.split.train) {
    const Trajectory& tr = runs.file(sp);
    support_samples(out.blend.physics, std::span(tr.s).subspan(sp.lo, sp.size()), std::span(tr.v).subspan(sp.lo, sp.size()),
                    std::span(tr.vl).subspan(sp.lo, sp.size()), v, z);
  }
  const auto ramps = SupportBlend::ramps(out.blend.physics, options.band);
  out.blend.support = SupportGrid::from_samples(options.grid, v, z, ramps[0], ramps[1]);
  physics_record["params"] = acc_params_to_json(out.blend.physics);
  out.record = {{"physics", physics_record},
                {"band", options.band},
                {"support_rows", v.size()},
                {"occupied_cells", out.blend.support.occupied_cells()},
                {"ramp_v", ramps[0]},
                {"ramp_z", ramps[1]}};
  return out;
}

}  // namespace racer
