#include "train/rdc_analysis.h"

#include <stdexcept>

#include "net/net_eval.h"

namespace racer {

RdcRates rdc_rates(const Eigen::MatrixXd& d) {
  if (d.rows() == 0 || d.cols() != 3) throw std::invalid_argument("rdc_rates: expected a non-empty points x 3 matrix");
  const double n = static_cast<double>(d.rows());
  RdcRates r;
  r.points = static_cast<std::size_t>(d.rows());
  r.dv_pct = 100.0 * static_cast<double>((d.col(0).array() > 0.0).count()) / n;
  r.ds_pct = 100.0 * static_cast<double>((d.col(1).array() < 0.0).count()) / n;
  r.dr_pct = 100.0 * static_cast<double>((d.col(2).array() < 0.0).count()) / n;
  r.max_dadv = d.col(0).maxCoeff();
  r.min_dads = d.col(1).minCoeff();
  r.min_dadr = d.col(2).minCoeff();
  return r;
}

RdcReport rdc_analysis(const NetSpec& spec, const NetWeights& w, const NetBatch& points) {
  RdcReport r;
  r.phy = rdc_rates(net_input_derivatives(spec, w, points, InputDerivative::kPhy));
  r.total = rdc_rates(net_input_derivatives(spec, w, points, InputDerivative::kTotal));
  r.window = rdc_rates(net_input_derivatives(spec, w, points, InputDerivative::kWindow));
  return r;
}

nlohmann::json to_json(const RdcRates& r) {
  return {{"points", r.points},          {"viol_dv_pct", r.dv_pct},     {"viol_ds_pct", r.ds_pct},
          {"viol_dr_pct", r.dr_pct},     {"max_dadv", r.max_dadv},      {"min_dads", r.min_dads},
          {"min_dadr", r.min_dadr}};
}

nlohmann::json to_json(const RdcReport& r) {
  return {{"phy", to_json(r.phy)}, {"total", to_json(r.total)}, {"window", to_json(r.window)}};
}

}  // namespace racer
