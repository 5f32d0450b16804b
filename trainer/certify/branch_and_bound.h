#pragma once
// Branch-and-bound over the (s, v, r) box, the proving half of certify() for networks (certify.h):
// every box's interval bounds (net_bounds.h) either decide an open constraint there (proved: the
// bound holds; refuted: it fails everywhere in the box, confirmed at the box's centre) or the box
// is split in half along its widest coordinate relative to the original box. The box where a
// constraint may fail the most is split first. A constraint is proved when every leaf proved it;
// boxes that cannot be split further, or are left when the box limit or the budget runs out, stay
// undecided for their open constraints.
#include <chrono>
#include <cstddef>
#include <limits>
#include <optional>
#include <vector>

#include "certify/certify.h"
#include "certify/net_bounds.h"
#include "runtime/net_model.h"

namespace racer {

// One constraint: a derivative (kTotalDerivative / kPhyDerivative) and a direction (0 da/dv, 1
// da/ds, 2 da/dr), and what the search and branch-and-bound found about it.
struct ProblemState {
  int derivative = 0, direction = 0;
  double proved_volume = 0;
  double proved_worst = -std::numeric_limits<double>::infinity();  // max excess over proved leaves
  double box_worst = -std::numeric_limits<double>::infinity();     // max excess over all leaves
  bool unresolved = false;  // some leaf is open or violating at the end
  bool refuted = false;
  std::size_t boxes = 0, open_nodes = 0;
  double seconds = -1;  // when decided
  std::optional<Counterexample> ce;
};

// Runs branch-and-bound from the root box o.box for every problem not already refuted (by the
// counterexample search), until all are decided, o.max_boxes boxes are evaluated or o.budget_s has
// passed since t0. Updates `problems` and returns the number of boxes evaluated. `bounder` holds
// the history bounds for o.history and o.box.
std::size_t branch_and_bound(const NetModel& net, const CertifyOptions& o, std::vector<ProblemState>& problems,
                             std::chrono::steady_clock::time_point t0, NetBounder& bounder);

}  // namespace racer
