#pragma once
// The sign pattern that makes the network of net_spec.h rational by construction ("racer-m").
//
// With seq_sees_current == false the current state enters only through X_phy = (v, s, r), so the
// total derivative w.r.t. the current state is the X_phy path alone:
//   zp = tanh(phy_W x + phy_b),  m = tanh(merge_W [zs; zp] + merge_b),  a = out_W m + out_b.
// If phy_W's v column is <= 0 and its s and r columns are >= 0, every zp unit is non-increasing in v
// and non-decreasing in s and r (tanh is increasing, and z-scoring divides by a positive std). If the
// phy half of merge_W is >= 0 and out_W >= 0, a is a non-decreasing function of every zp unit. So
// da/dv <= 0, da/ds >= 0 and da/dr >= 0 hold for ANY history and ANY weights obeying the pattern:
// the sequence branch zs is free (it shifts the operating point, never the sign of a slope).
//
// Training keeps the pattern by projection after every optimiser step (projected Adam), so the
// stored weights obey it exactly and inference needs no special path; loading a monotone network
// re-checks the pattern (a hand-edited file cannot claim a guarantee it does not have).
#include <algorithm>
#include <cmath>
#include <optional>
#include <string>

#include "models/net_spec.h"

namespace racer {

// Calls f(entry, sign, field, row, col) (entry is const for const weights) for every sign-constrained weight entry: sign +1 means the
// entry must be >= 0, -1 means <= 0. Unconstrained entries (LSTM, sequence branch, biases, the
// sequence half of merge_W) are not visited.
template <class Weights, class F>
void for_each_monotone_entry(Weights& w, F&& f) {
  // X_phy feature order is (v, s, r): column 0 must not increase a, columns 1 and 2 must not decrease it.
  for (Eigen::Index c = 0; c < w.phy_W.cols(); ++c)
    for (Eigen::Index r = 0; r < w.phy_W.rows(); ++r) f(w.phy_W(r, c), c == 0 ? -1 : +1, "phy_W", r, c);
  const Eigen::Index D = w.phy_W.rows();
  for (Eigen::Index c = D; c < w.merge_W.cols(); ++c)
    for (Eigen::Index r = 0; r < w.merge_W.rows(); ++r) f(w.merge_W(r, c), +1, "merge_W", r, c);
  for (Eigen::Index c = 0; c < w.out_W.cols(); ++c)
    for (Eigen::Index r = 0; r < w.out_W.rows(); ++r) f(w.out_W(r, c), +1, "out_W", r, c);
}

// Euclidean projection onto the pattern (clamps each constrained entry at 0).
inline void project_monotone(NetWeights& w) {
  for_each_monotone_entry(w, [](double& x, int sign, const char*, Eigen::Index, Eigen::Index) {
    x = sign > 0 ? std::max(x, 0.0) : std::min(x, 0.0);
  });
}

// An initial point inside the pattern that keeps the initialiser's magnitudes (clamping would zero
// half the constrained weights and with them half the physical path's gradient).
inline void sign_initial_weights(NetWeights& w) {
  for_each_monotone_entry(w, [](double& x, int sign, const char*, Eigen::Index, Eigen::Index) {
    x = sign * std::abs(x);
  });
}

// The first entry that breaks the pattern: the weight's name ("merge_W") and what is wrong
// ("entry (3,40) = -0.12 must be >= 0"); nullopt if none.
struct MonotoneViolation {
  std::string field, message;
};
inline std::optional<MonotoneViolation> monotone_violation(const NetWeights& w) {
  std::optional<MonotoneViolation> bad;
  for_each_monotone_entry(w, [&bad](const double& x, int sign, const char* field, Eigen::Index r, Eigen::Index c) {
    if (bad) return;
    if ((sign > 0 && !(x >= 0)) || (sign < 0 && !(x <= 0))) {
      bad = MonotoneViolation{field, "entry (" + std::to_string(r) + "," + std::to_string(c) + ") = " +
                                         std::to_string(x) + (sign > 0 ? " must be >= 0" : " must be <= 0")};
    }
  });
  return bad;
}

}  // namespace racer
