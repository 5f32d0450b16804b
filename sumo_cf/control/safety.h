#pragma once
// The driver / emergency-braking layer behind racer's controller (--safety). Real ACC cars have a
// driver and AEB behind the controller; a penetration study whose model cars crash into each other
// measures the crashes, not the traffic. With --safety sumo:
//   * Bound: a controlled car drives as the "guard" vType (guard_type_id: the scenario's vType with
//     SUMO's Krauss safe speed, tau = headway_s, decel = emergencyDecel = decel, sigma 0) under
//     speed mode kGuardSpeedMode. SUMO then caps every racer command at its safe speed (the
//     fastest speed from which the car can still stop behind its leader, braking at `decel` after
//     headway_s, even if the leader brakes as hard) and keeps its deceleration within `decel`, so a
//     controlled car cannot collide (SUMO's collision-freedom of its safe speed). Every step where
//     SUMO applied another speed than racer commanded counts as an intervention.
//     (Why not the scenario's own vType: SUMO's safe speed is its car-following model's followSpeed,
//     and for the ACC model that is the ACC law itself; bounding by it would replace the model by
//     SUMO's ACC whenever that is slower.)
//   * Hand-over: where the current state leaves the model's training envelope (eval/envelope.h:
//     below its slowest or above its fastest trained speed, or closer than its shortest trained
//     gap), the car is handed to SUMO's model of its own vType (setType back, setSpeed -1, speed
//     mode 31) and taken back by the policy's hysteresis (HandoverLatch); counted per step. While
//     its gap is below the model's shortest trained gap (plus the take-back margin: a cut-in, a
//     merge) it keeps the guard instead: racer asks for the free-road rule's speed and SUMO's safe
//     speed brakes it, so the bound holds whatever the user's model of the vType is (an IDM, or a
//     type that may brake less than the cut-in needs) until the gap is the model's again.
// With --safety off (model evaluation: platoon replays, parity) racer's command is applied exactly
// but for the traffic rules (kSpeedModeRules: red lights and right of way; on racer's own roads
// there are none, so there the command is applied exactly) and the model is always fed the
// policy's clamped state.
// In both modes a step SUMO changed for a red or yellow light is a signal stop (counted apart: a
// car stopping at a red light is no safety intervention), and a car that crosses a stop line on red
// is counted as a red-light violation.
#include <filesystem>
#include <string>

#include <pugixml.hpp>

#include "eval/envelope.h"
#include "sim/scenario.h"

namespace racer::sumo {

enum class SafetyMode { kOff, kSumo };
SafetyMode parse_safety(const std::string& name);  // "off" | "sumo"; InputError otherwise
std::string to_string(SafetyMode mode);

struct SafetyOptions {
  SafetyMode mode = SafetyMode::kOff;
  double headway_s = 0.3;  // the guard's reaction time in SUMO's safe speed (>= the step)
  double decel = 9.0;      // the braking it assumes available, and the hardest braking a command may ask
  double accel = 10.0;     // the guard's accel: far above any ACC command, so it bounds nothing
  EnvelopePolicyOptions handover;  // take-back margins and hold (eval/envelope.h)
  bool on() const { return mode != SafetyMode::kOff; }
};

// SUMO speed modes: bit 0 safe speed, 1 max accel, 2 max decel, 3 junction priority, 4 red light.
// --safety off: racer's command as given, but for the traffic rules: a car stops at a red light and
// yields where a junction's right of way says so (bits 3 and 4; bit 5 clear, SUMO's default, also
// respects foes already on the junction). Only the car-following safe speed (bit 0) and the
// vType's accel and decel limits are off. On 1.15 these bits hold without bit 0: SUMO's
// corridor.sumocfg with a third of its cars at a constant 13 m/s commanded had 98 red-light
// crossings under mode 0 and none under this mode (a TraCI script, measured when this was written).
inline constexpr int kSpeedModeRules = 8 | 16;
inline constexpr int kSpeedModeSumo = 31;     // SUMO's default: all checks (SUMO drives, or bounds)
inline constexpr int kGuardSpeedMode = 1 | 4 | 8 | 16;  // all but max accel: the guard bounds, never slows acceleration

std::string guard_type_id(const VehicleTypeSpec& base);  // base.id + "_guard"
// InputError unless SUMO's safe speed with these options is collision-free at this step
// (headway_s >= step_s) and the guard's decel and accel are positive. Every guard is checked so.
void check_guard(const SafetyOptions& safety, double step_s);
// Writes the guard vType as a SUMO additional file into dir (for SessionOptions::additional_files)
// and returns its path. Throws InputError for headway_s < step_s or decel <= 0.
std::filesystem::path write_guard_vtype(const std::filesystem::path& dir, const VehicleTypeSpec& base,
                                        const SafetyOptions& safety, double step_s);

// The guard of a vType racer did not write (`racer-sumo run` on a user's scenario; one per
// controlled vType): the user's <vType> element with its vClass, emission class, geometry, speed
// factor, lane-change and junction-model attributes and its <param>s kept, so lanes, fuel and lane
// changes stay the car's, and its car-following replaced by the guard's (Krauss, sigma 0, tau =
// headway_s, decel = emergencyDecel = safety.decel, accel = safety.accel, actionStepLength = the
// step: a user's longer action step would make SUMO apply the bound only every so often). An empty `user_vtype`
// (one of SUMO's default types) gives SUMO's passenger defaults. Appended to `parent`. Throws
// InputError like write_guard_vtype.
void append_guard_vtype(pugi::xml_node parent, const std::string& guard_id, pugi::xml_node user_vtype,
                        const SafetyOptions& safety, double step_s);

}  // namespace racer::sumo
