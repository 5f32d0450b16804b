#pragma once
// The ACC's set-speed controller, and how a car-following command yields to it: ONE rule for the
// SUMO controller (sumo_cf/control/controller.h) and, as an option, the offline closed loop
// (eval/closed_loop.h), so both drive the same command.
//
// Free road (nothing to follow within the look-ahead L) an ACC holds its set speed:
//   a_free(v) = clamp(gain (v_set - v), -decel_max, accel_max).
// While it follows, a real ACC commands the smaller of its speed and gap controllers. So does
// racer, and near the look-ahead the model's command fades into a_free over a band:
//   u(s) = clamp((s - (L - band)) / band, 0, 1)
//   a = min(a_free, a_follow + u (a_free - a_follow)^+).
// Why this shape: beyond L the command is a_free(v), whatever s and r; a command non-decreasing in
// s must then be <= a_free(v) at every s < L, so capping by a_free everywhere is forced by
// rationality, not chosen. The fade makes it continuous at L (u = 1 gives max(a_follow, a_free)
// under the min, i.e. a_free), where the model's command used to switch to the P-controller in one
// step. Rational whenever a_follow is: with I = [a_free > a_follow],
//   d/ds = a_follow_s (1 - u I) + u' (a_free - a_follow)^+ >= 0,
//   d/dv = a_follow_v (1 - u I) + u I a_free_v <= 0,   d/dr = a_follow_r (1 - u I) >= 0,
// and the min of two such functions keeps the signs (a_free itself: <= 0 in v, 0 in s and r).
namespace racer {

struct SetSpeedControl {
  double v_set = 0;          // m/s (in SUMO: the lane's limit for the car, Vehicle.getAllowedSpeed)
  double gain = 0.4;         // 1/s: a typical ACC speed-control gain (reaches v_set in ~ 5-10 s)
  double accel_max = 2.6;    // m/s^2: the vehicle's (its vType's) bounds of the set-speed command
  double decel_max = 4.5;    // m/s^2 (a magnitude)
  double lookahead_m = 200;  // L: beyond it nothing is followed
  double band_m = 50;        // the last stretch of the look-ahead over which the model fades out
};

// clamp(gain (v_set - v), -|decel_max|, max(0, accel_max)).
double set_speed_accel(const SetSpeedControl& c, double v);

struct SetSpeedCommand {
  double a = 0;
  // The set-speed controller has the command: the cap binds, or the fade gives it more than half.
  bool set_speed_drives = false;
};

// The command for a car following at gap s (the spacing its command was computed for) at speed v
// whose car-following command is a_follow (see the top). A non-finite a_follow stays as it is (the
// caller releases the car).
SetSpeedCommand follow_under_set_speed(const SetSpeedControl& c, double a_follow, double s, double v);

}  // namespace racer
