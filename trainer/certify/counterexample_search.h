#pragma once
// The counterexample search of the certifier: concrete current states in the box with concrete
// histories, the exact derivatives of a whole batch at once (net_input_derivatives, double), then
// local random search around the worst few. Run before branch-and-bound so a net that violates a
// constraint is refuted in a fraction of a second.
//
// Histories are drawn so that they are admissible for the claim: physically consistent ones,
// integrated backwards from the current state with random follower and leader accelerations (dt =
// 0.1 s, the paper's Euler step), stationary ones (every row the current state), and, for
// HistoryClaim::kAny, rows drawn from a wide range around the box. For HistoryClaim::kBox every row
// is clipped into the box.
//
// Every counterexample certify() reports, whoever found it, is built by make_counterexample, which
// re-checks the exact derivative with a central finite difference of the model itself.
#include <array>
#include <chrono>
#include <cstdint>
#include <vector>

#include "certify/certify.h"
#include "certify/state_box.h"
#include "models/car_following_model.h"
#include "models/net_spec.h"

namespace racer {

struct SearchTarget {
  int derivative = 0;  // kTotalDerivative / kPhyDerivative (net_bounds.h)
  int direction = 0;   // 0 = da/dv, 1 = da/ds, 2 = da/dr
};

// How much a derivative value violates its constraint (> 0 violates): da/dv itself, -da/ds, -da/dr.
double violation(int direction, double derivative);

struct SearchBest {
  double violation = -1e300;    // of the best window found (may be <= 0: nothing violates)
  double derivative = 0;        // the exact derivative there
  std::vector<CfState> window;  // history_length() states, oldest first
};

// One best window per target. Stops refining at the deadline (the first batch always runs).
std::vector<SearchBest> search_counterexamples(const NetSpec& spec, const NetWeights& weights, const StateBox& box,
                                               HistoryClaim claim, const std::vector<SearchTarget>& targets,
                                               int samples, std::uint64_t seed,
                                               std::chrono::steady_clock::time_point deadline);

// The counterexample at `window` (history_length() states, oldest first) whose exact derivative
// along `direction` is `exact`, re-checked by a central finite difference (step 1e-3) of the
// model's acceleration: total moves the current state, phy moves X_phy alone (through the trainer's
// network when the LSTM also reads the current row). fd_agrees: the difference violates too.
Counterexample make_counterexample(const CarFollowingModel& model, const std::vector<CfState>& window, int direction,
                                   int derivative, double exact);

// `count` windows of `window` states (oldest first, back to back) drawn as the search draws them:
// every history style in turn, admissible for the claim (certify's fp32 check samples with it).
std::vector<CfState> sample_windows(const StateBox& box, HistoryClaim claim, int window, std::size_t count,
                                    std::uint64_t seed);

// The exact derivatives (B x 3: da/dv, da/ds, da/dr) of windows (B * history_length() states).
Eigen::MatrixXd window_derivatives(const NetSpec& spec, const NetWeights& weights, const std::vector<CfState>& windows,
                                   int derivative);

}  // namespace racer
