#pragma once
// racer-train certify: PROVE the rational driving constraints (paper §3)
//   da/dv <= 0,  da/ds >= 0,  da/dr >= 0
// over a whole box of current states (and every history of a claim, see state_box.h), or REFUTE
// them with a concrete counterexample re-checked by the exact autodiff (net_input_derivatives) and a
// central finite difference. The paper checks them only at test points.
//
// Networks (any NetModel, whatever its kind: the certifier works from spec + weights): interval
// bound propagation of value and tangents (net_bounds.h) with branch-and-bound on the (s, v, r) box
// (branch_and_bound.h), and a counterexample search (sampled states and histories, then local
// refinement; counterexample_search.h) run first so refutation is fast. OVRV and the ACC law are exact
// (piecewise linear: the worst slope of their pieces, e.g. da/ds = k1 for OVRV). Other kinds: InputError.
//
// Statuses: proved = the bound holds over the whole box (every sub-box proved); refuted = a
// concrete (state, history) violates the constraint strictly (by more than kViolationTol) under the
// exact autodiff; unknown = neither within the budget.
#include <array>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "certify/state_box.h"
#include "models/car_following_model.h"

namespace racer {

// A counterexample must violate by more than this (m/s^2 per unit of the state coordinate), so
// rounding noise around an exactly flat direction is never reported.
inline constexpr double kViolationTol = 1e-9;

enum class DerivativeSet { kBoth, kTotal, kPhy };

struct CertifyProgress {
  std::size_t boxes = 0, open = 0;  // boxes evaluated, boxes still in the queue
  double seconds = 0;
  int open_constraints = 0;
};

struct CertifyOptions {
  StateBox box = default_state_box();
  HistoryClaim history = HistoryClaim::kAny;
  DerivativeSet derivatives = DerivativeSet::kBoth;
  double budget_s = 50;            // wall-clock budget for search + branch-and-bound
  std::size_t max_boxes = 200000;  // boxes evaluated, all constraints together
  std::uint64_t seed = 0;
  int search_samples = 4096;       // concrete (state, history) samples of the counterexample search
  int fp32_samples = 256;          // (state, history) samples of the fp32 check, 3 x 32 steps each
  std::function<void(const CertifyProgress&)> progress;  // called about every 0.25 s when set
};

struct Counterexample {
  double s = 0, v = 0, r = 0;             // the current state
  std::vector<std::array<double, 3>> window;  // [s, v, vl] rows, oldest first, the current one last
  double derivative = 0;                  // exact autodiff (or the exact OVRV formula)
  double fd_derivative = 0;               // central finite difference of the model's acceleration
  std::string fd_method;                  // what the finite difference moved
  bool fd_agrees = false;                 // the finite difference violates the constraint too
};

struct ConstraintVerdict {
  std::string constraint;  // "da/dv<=0", "da/ds>=0", "da/dr>=0"
  std::string derivative;  // "total" | "phy"
  enum Status { kProved, kRefuted, kUnknown } status = kUnknown;
  // The certified bound over the proved part (max of the upper bounds of da/dv, min of the lower
  // bounds of da/ds and da/dr, over the proved sub-boxes); NaN if nothing was proved.
  double bound = 0;
  // A sound bound of the same side over the WHOLE box (every leaf box, proved or not).
  double box_bound = 0;
  // The same side's bound at the box's centre state alone (histories of the claim only). When it
  // already violates the constraint, splitting cannot prove it: the history bound is the limit.
  double centre_bound = 0;
  double proved_fraction = 0;  // of the box volume (a pinned coordinate counts as width 1)
  std::size_t boxes = 0;       // boxes evaluated while this constraint was open
  double seconds = 0;          // until it was decided (or the budget ran out)
  std::optional<Counterexample> counterexample;
};

const char* to_string(ConstraintVerdict::Status s);

// The fp32 path: what SUMO and evaluate run (runtime/net_kernels.h), not the double network the
// verdicts above are about (certify/fp32_path.h).
//   proved      a network rational by its sign pattern (monotone, past-only) whose fp32 kernels
//               use only operations monotone as rounded: the command is non-increasing in v (at
//               fixed leader speed) and non-decreasing in s and in the leader's speed, exactly,
//               for every state and history; the search below found nothing against it.
//   refuted     a network with the sign pattern, and a concrete pair of states, one coordinate a
//               few ulps apart, where its fp32 command moves against its sign.
//   not_claimed any other network: the signs are proved for the double network only; its fp32
//               rounding (mixed-sign sums cancel) can move the command the wrong way by a few
//               ulps: worst_wrong_way says by how much the search saw it do so, and the
//               counterexample is that pair.
struct Fp32Counterexample {
  std::string coordinate;  // "v", "s" or "vl" (the one moved; the others held)
  std::vector<std::array<double, 3>> window;  // [s, v, vl] rows of the first state, oldest first
  double from = 0, to = 0;                    // the coordinate's two values
  double a_from = 0, a_to = 0;                // the fp32 commands there (m/s^2)
};
struct Fp32PathVerdict {
  enum Status { kProved, kRefuted, kNotClaimed } status = kNotClaimed;
  std::string argument;         // why it holds, or what was not claimed, in words
  std::size_t pairs = 0;        // neighbouring pairs of states the search compared
  double worst_wrong_way = 0;   // the largest step against a sign it saw (m/s^2, 0 if none)
  std::optional<Fp32Counterexample> counterexample;
};
const char* to_string(Fp32PathVerdict::Status s);

struct CertifyReport {
  std::string kind;
  CertifyOptions options;  // what was asked (the progress callback is not reported)
  std::string claim;       // the claim a "proved" makes, in words
  std::vector<ConstraintVerdict> verdicts;
  std::optional<Fp32PathVerdict> fp32;  // networks only
  std::size_t boxes = 0;   // boxes evaluated in total
  double seconds = 0;
  bool all_proved() const;
  bool any_refuted() const;
  nlohmann::json to_json() const;
};

// The box of current states the runtime feeds `model`, certify's and compare's default (meta: the
// model file's). A network not defined everywhere reads every state, and every history row,
// clamped into its envelope (eval/envelope.h: the file's, or the wide default s 0.5..150, v 0..45,
// r -20..20), so that box covers every state it can be asked about in SUMO or evaluate; a blend's
// learned part reads its own envelope the same way (certify uses that one whatever the box). A law
// defined everywhere reads the true state; its bound is over all states, and the wide default box
// only names where it is reported. InputError (naming `source`) on a malformed envelope.
StateBox runtime_state_box(const CarFollowingModel& model, const nlohmann::json& meta, const std::string& source);

// Throws InputError for kinds other than ovrv and networks, and for an invalid box or budget.
CertifyReport certify(const CarFollowingModel& model, const CertifyOptions& o);

}  // namespace racer
