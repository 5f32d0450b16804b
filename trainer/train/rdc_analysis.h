#pragma once
// Rational-driving-constraint (RDC) violation rates of a network at given points (paper §3, and
// the reference's rdc_rates): the share of points with da/dv > 0, da/ds < 0 and da/dr < 0 (strict
// sign tests, so an exactly flat direction is not a violation). Three derivatives, as the
// reference reports them:
//   phy     w.r.t. the dense branch's X_phy only: what the paper's RACER penalty constrains;
//   total   the current state changed (X_phy and the window's last row), the history held fixed;
//   window  the state changed in every row of the window and in X_phy (a persistent change).
// With a past-only window (NetSpec.seq_sees_current == false) total equals phy by construction.
#include <cstddef>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "models/net_spec.h"
#include "net/net_batch.h"

namespace racer {

struct RdcRates {
  std::size_t points = 0;
  double dv_pct = 0, ds_pct = 0, dr_pct = 0;        // % violating each constraint
  double max_dadv = 0, min_dads = 0, min_dadr = 0;  // the worst value of each derivative
};

// d: points x 3, columns da/dv, da/ds, da/dr (physical units). std::invalid_argument if empty.
RdcRates rdc_rates(const Eigen::MatrixXd& d);

struct RdcReport {
  RdcRates phy, total, window;
};

RdcReport rdc_analysis(const NetSpec& spec, const NetWeights& weights, const NetBatch& points);

nlohmann::json to_json(const RdcRates& r);
nlohmann::json to_json(const RdcReport& r);  // {"phy": {...}, "total": {...}, "window": {...}}

}  // namespace racer
