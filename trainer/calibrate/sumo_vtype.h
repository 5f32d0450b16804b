#pragma once
// A calibrated law as a SUMO vType, so a user can drop a calibrated car into any scenario and run it
// at SUMO's full speed with SUMO's own car-following model (no racer in the loop):
//   acc  -> carFollowModel="ACC" (MSCFModel_ACC, Milanes & Shladover), every gain mapped onto its
//           modes: speed control -k_set; gap control and gap closing (k_s, k_v); collision avoidance
//           (k_s + k_ca_s, k_v + k_ca_v); tau = T, accel = a_max, decel = b_max, maxSpeed = v_set;
//           length 5 m and minGap = max(0, s0 - 5): SUMO 1.15's ACC was measured to hold
//           minGap + T v + its own length (+ up to 2 m below 15 m/s; scripts/acc_vtype_check.sh),
//           so a standstill gap s0 under 5 m cannot be matched through minGap (docs/results.md).
//   idm  -> carFollowModel="IDM" (the same law as models/idm.h, SUMO's form of it).
// SUMO's ACC is not racer's to the letter: it SWITCHES between its modes on thresholds (speed
// control beyond 120 m of gap, gap control inside 0.2 m and 0.1 m/s of the desired state,
// collision avoidance whenever the gap is short of the desired one, with the stronger speed gain
// also while opening), where racer's law takes the smaller of the continuous pieces, and it has no
// closing brake or safe-speed piece (SUMO bounds every car by its own safe speed instead). Its
// trajectories therefore differ where the modes disagree; docs/results.md measures by how much.
#include <string>

#include <nlohmann/json.hpp>

namespace racer {

// Can `kind` be written as a SUMO vType? ("acc", "idm")
bool has_sumo_vtype(const std::string& kind);
// One <vType> element for a model of `kind` with the file's params object, id `id`; `min_gap_m`
// is the vType's minGap for SUMO's own safe-gap checks. Throws std::invalid_argument for other kinds.
std::string sumo_vtype_xml(const std::string& kind, const nlohmann::json& params, const std::string& id);
// A whole additional file holding the given vType elements.
std::string sumo_additional_xml(const std::string& vtypes_xml, const std::string& comment);

}  // namespace racer
