// eval/set_speed.h: the set-speed rule's command, and a followed command yielding to it: capped by
// it everywhere, fading into it over the look-ahead's last band, so the command is continuous at
// the look-ahead and keeps the rational driving signs across it (grid checks of the three
// monotonicities with a rational car-following law under it).
#include <algorithm>
#include <cmath>

#include <gtest/gtest.h>

#include "eval/set_speed.h"
#include "models/ovrv.h"

namespace racer {
namespace {

SetSpeedControl control() {
  SetSpeedControl c;
  c.v_set = 30.0;
  c.gain = 0.4;
  c.accel_max = 2.6;
  c.decel_max = 4.5;
  c.lookahead_m = 200.0;
  c.band_m = 50.0;
  return c;
}

// What beyond the look-ahead drives: nothing followed, the set-speed rule alone.
double free_road(const SetSpeedControl& c, double v) { return set_speed_accel(c, v); }

// The followed command at state (s, v, r) for a weakly spacing-controlled OVRV (rational:
// da/ds = k1 > 0, da/dv = -k1 tau < 0, da/dr = k2 > 0), which at the look-ahead may want more or
// less than the set-speed rule.
double command(const SetSpeedControl& c, double s, double v, double r) {
  const double a_follow = ovrv_acceleration(0.01, 0.3, 2.0, 1.5, s, v, r);
  return s >= c.lookahead_m ? free_road(c, v) : follow_under_set_speed(c, a_follow, s, v).a;
}

TEST(SetSpeed, TheRuleIsAClampedPController) {
  const SetSpeedControl c = control();
  EXPECT_DOUBLE_EQ(set_speed_accel(c, 25.0), 2.0);
  EXPECT_DOUBLE_EQ(set_speed_accel(c, 10.0), 2.6);
  EXPECT_DOUBLE_EQ(set_speed_accel(c, 50.0), -4.5);
}

TEST(SetSpeed, AFollowedCommandIsCappedByTheRuleAndSaysWhoDrives) {
  const SetSpeedControl c = control();
  // Close behind, the model's braking stands; its wish to accelerate beyond the rule does not.
  SetSpeedCommand k = follow_under_set_speed(c, -3.0, 20.0, 25.0);
  EXPECT_DOUBLE_EQ(k.a, -3.0);
  EXPECT_FALSE(k.set_speed_drives);
  k = follow_under_set_speed(c, 2.5, 20.0, 25.0);
  EXPECT_DOUBLE_EQ(k.a, 2.0);
  EXPECT_TRUE(k.set_speed_drives);
  // In the band: the model's command moves towards the rule's, which has it past the middle.
  k = follow_under_set_speed(c, -3.0, 160.0, 25.0);  // u = 0.2
  EXPECT_NEAR(k.a, -3.0 + 0.2 * 5.0, 1e-12);
  EXPECT_FALSE(k.set_speed_drives);
  k = follow_under_set_speed(c, -3.0, 190.0, 25.0);  // u = 0.8
  EXPECT_NEAR(k.a, -3.0 + 0.8 * 5.0, 1e-12);
  EXPECT_TRUE(k.set_speed_drives);
  EXPECT_TRUE(std::isnan(follow_under_set_speed(c, std::nan(""), 20.0, 25.0).a));
}

TEST(SetSpeed, TheCommandIsContinuousAtTheLookAhead) {
  const SetSpeedControl c = control();
  for (const double v : {5.0, 20.0, 29.0, 35.0})
    for (const double r : {-15.0, -3.0, 0.0, 4.0, 12.0}) {
      const double at = free_road(c, v);
      for (const double eps : {1e-2, 1e-4, 1e-6}) {
        EXPECT_NEAR(command(c, c.lookahead_m - eps, v, r), at, 0.2 * eps + 1e-12) << v << " " << r << " " << eps;
      }
    }
}

TEST(SetSpeed, TheCommandKeepsTheRationalSignsAcrossTheBandAndTheLookAhead) {
  const SetSpeedControl c = control();
  const double h = 0.05;
  int checked = 0;
  for (double s = 100.0; s <= 230.0; s += 1.3)
    for (double v = 0.0; v <= 40.0; v += 1.7)
      for (double r = -15.0; r <= 15.0; r += 1.1) {
        const double a = command(c, s, v, r);
        EXPECT_GE(command(c, s + h, v, r), a - 1e-12) << "da/ds at " << s << " " << v << " " << r;
        EXPECT_LE(command(c, s, v + h, r), a + 1e-12) << "da/dv at " << s << " " << v << " " << r;
        EXPECT_GE(command(c, s, v, r + h), a - 1e-12) << "da/dr at " << s << " " << v << " " << r;
        ++checked;
      }
  EXPECT_GT(checked, 50000);
}

}  // namespace
}  // namespace racer
