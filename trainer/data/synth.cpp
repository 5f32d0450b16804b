// The virtual ACC test track: lead protocols, the hidden follower law, its simulation and the
// measurement noise. Everything that reaches the output is computed with IEEE-754 operations that
// are exactly specified (+, -, *, /, sqrt, floor, frexp, ldexp), so one seed gives the same bits
// with any compiler, libm or CPU (assuming no FMA contraction, which ISO C++ mode disables in GCC).
#include "data/synth.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <stdexcept>
#include <utility>

#include "common/error.h"
#include "eval/integrator.h"

// Fused multiply-adds round differently from a multiply then an add. GCC does not contract in ISO
// C++ mode (-std=c++20); Clang does unless told not to, here.
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#endif

namespace racer {
namespace {

// ---------------------------------------------------------------------------------------------
// Deterministic transcendentals. libm's exp/log/sin are not required to be correctly rounded, so
// glibc, musl and macOS may differ in the last bit; these use only exactly-rounded operations.
// Accuracy is ~1e-16 relative, far below anything the track needs.

constexpr double kPi = 3.14159265358979311600e+00;
constexpr double kHalfPi = 1.57079632679489655800e+00;
constexpr double kTwoPi = 6.28318530717958623200e+00;
constexpr double kTwoPiLo = 2.44929359829470635445e-16;  // 2 pi - kTwoPi
// ln 2 split as in fdlibm: kLn2Hi has trailing zero bits, so k * kLn2Hi is exact for |k| < 2^20.
constexpr double kLn2Hi = 6.93147180369123816490e-01;
constexpr double kLn2Lo = 1.90821492927058770002e-10;
constexpr double kInvLn2 = 1.44269504088896338700e+00;
constexpr double kSqrtHalf = 7.07106781186547572737e-01;

// Series coefficients, computed at compile time (IEEE division, correctly rounded) so the loops
// below multiply instead of divide.
constexpr std::array<double, 26> kInverse = [] {
  std::array<double, 26> c{};
  for (int n = 1; n < 26; ++n) c[n] = 1.0 / n;
  return c;
}();
constexpr std::array<double, 13> kSinFactor = [] {  // 1 / ((2n)(2n+1))
  std::array<double, 13> c{};
  for (int n = 1; n < 13; ++n) c[n] = 1.0 / ((2.0 * n) * (2.0 * n + 1.0));
  return c;
}();

// exp(x) for |x| < 700: x = k ln2 + r with |r| <= ln2/2, Taylor series of degree 17 in r.
double det_exp(double x) {
  const double k = std::floor(x * kInvLn2 + 0.5);
  const double r = (x - k * kLn2Hi) - k * kLn2Lo;
  double p = 1.0;
  for (int n = 17; n >= 1; --n) p = 1.0 + p * r * kInverse[n];
  return std::ldexp(p, static_cast<int>(k));
}

// log(x) for finite x > 0: x = m 2^e with m in [sqrt(1/2), sqrt(2)), log m = 2 atanh((m-1)/(m+1)).
double det_log(double x) {
  int e = 0;
  double m = std::frexp(x, &e);
  if (m < kSqrtHalf) {
    m *= 2.0;
    --e;
  }
  const double z = (m - 1.0) / (m + 1.0);  // |z| <= 0.1716
  const double z2 = z * z;
  double sum = 0.0;
  for (int n = 25; n >= 1; n -= 2) sum = kInverse[n] + z2 * sum;
  const double de = static_cast<double>(e);
  return de * kLn2Hi + (de * kLn2Lo + 2.0 * z * sum);
}

// sin(x) for moderate |x| (phases here stay below 1e3): reduce to [-pi/2, pi/2], Taylor degree 25.
double det_sin(double x) {
  const double q = std::floor(x / kTwoPi + 0.5);
  double y = (x - q * kTwoPi) - q * kTwoPiLo;
  if (y > kHalfPi) {
    y = kPi - y;
  } else if (y < -kHalfPi) {
    y = -kPi - y;
  }
  const double y2 = y * y;
  double p = 1.0;
  for (int n = 12; n >= 1; --n) p = 1.0 - p * y2 * kSinFactor[n];
  return y * p;
}

double det_cos(double x) { return det_sin(x + kHalfPi); }

// ---------------------------------------------------------------------------------------------
// xoshiro256** seeded through splitmix64 (both public domain, Blackman & Vigna): small, fast and
// fully specified, unlike std:: engines' seeding and std:: distributions.

std::uint64_t splitmix64(std::uint64_t& x) {
  x += 0x9E3779B97F4A7C15ULL;
  std::uint64_t z = x;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

// Independent streams of one seed: the lead's, and one noise stream per gap setting.
constexpr std::uint64_t kLeadStream = 0x4C454144ULL;   // "LEAD"
constexpr std::uint64_t kNoiseStream = 0x4E4F4953ULL;  // "NOIS"

class Rng {
 public:
  Rng(std::uint64_t seed, std::uint64_t stream) {
    std::uint64_t x = seed;
    std::uint64_t h = splitmix64(x) ^ (stream * 0xD1B54A32D192ED03ULL);
    for (auto& w : s_) w = splitmix64(h);
  }

  std::uint64_t next() {
    const std::uint64_t result = rotl(s_[1] * 5, 7) * 9;
    const std::uint64_t t = s_[1] << 17;
    s_[2] ^= s_[0];
    s_[3] ^= s_[1];
    s_[1] ^= s_[2];
    s_[0] ^= s_[3];
    s_[2] ^= t;
    s_[3] = rotl(s_[3], 45);
    return result;
  }

  // Uniform on the open interval (0, 1): 53 random bits, centred, so log() never sees 0.
  double uniform01() { return (static_cast<double>(next() >> 11) + 0.5) * 0x1.0p-53; }
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform01(); }
  std::size_t index(std::size_t n) {
    return std::min(n - 1, static_cast<std::size_t>(uniform01() * static_cast<double>(n)));
  }

  // Standard normal by Box-Muller; the second value of each pair is kept for the next call.
  double normal() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    const double radius = std::sqrt(-2.0 * det_log(uniform01()));
    const double angle = kTwoPi * uniform01();
    spare_ = radius * det_sin(angle);
    has_spare_ = true;
    return radius * det_cos(angle);
  }

 private:
  static std::uint64_t rotl(std::uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  std::array<std::uint64_t, 4> s_{};
  double spare_ = 0.0;
  bool has_spare_ = false;
};

// ---------------------------------------------------------------------------------------------
// The lead: a speed reference per protocol block, tracked by a jerk-limited second-order driver.

constexpr double kDtSim = 0.01;   // s, integration step
constexpr int kSubsteps = 10;     // integration steps per recorded row
constexpr double kDtOut = kDtSim * kSubsteps;
constexpr double kRowsPerSecond = 10.0;
// The follower's ACC computes its command at 20 Hz (radar-rate control loops run at 10-50 Hz) and
// holds it; delay and actuator lag act on that held command at the integration step.
constexpr int kControlSubsteps = 5;

// Lead driver: a_des = clamp(a_ff + kv (v_ref + wander - vl)), acceleration approaches a_des at
// rate ka but never faster than the jerk limit. kv = 0.6/s, ka = 2.5/s give a damping ratio of 1.0
// (no overshoot of steps in the linear range), like a calm test driver on a planned profile.
constexpr double kLeadKv = 0.6;
constexpr double kLeadKa = 2.5;
// A human lead never holds a speed exactly: a slow wander of the reference (Ornstein-Uhlenbeck,
// 0.1 m/s sd, 5 s correlation) keeps the steady parts of the data informative. It is drawn every
// 0.1 s and interpolated linearly in between: smooth, and a tenth of the random draws.
constexpr double kWanderSd = 0.1;
constexpr double kWanderCorrS = 5.0;

struct LeadRef {
  double v_ref = 0.0;  // m/s
  double a_ff = 0.0;   // m/s^2, feed-forward (slope of the reference)
  double a_lo = -2.0;  // m/s^2, the driver's acceleration limits in this protocol
  double a_hi = 1.5;
  double jerk = 3.0;   // m/s^3
};

struct DipPlan {
  double t_start = 0.0;
  double depth = 0.0;    // m/s below the cruise speed
  double decel = 0.0;    // m/s^2, braking rate
  double hold = 0.0;     // s at the low speed
  double recover = 0.0;  // m/s^2, acceleration back to cruise
  double duration() const { return depth / decel + hold + depth / recover; }
};

struct BlockPlan {
  LeadProtocol protocol = LeadProtocol::kOscillatory;
  double t0 = 0.0;
  double t1 = 0.0;
  double base = 0.0, amp = 0.0, period = 0.0;  // oscillatory
  std::vector<double> step_t, step_v;          // steps: level step_v[i] from step_t[i]
  double cruise = 0.0;                         // dips
  std::vector<DipPlan> dips;

  LeadRef reference(double t) const {
    LeadRef ref;
    switch (protocol) {
      case LeadProtocol::kOscillatory: {
        // Phase from the block start, reduced to one period so the sine sees a small argument.
        const double cycles = (t - t0) / period;
        const double phase = kTwoPi * (cycles - std::floor(cycles));
        ref.v_ref = base + amp * det_sin(phase);
        ref.a_ff = amp * (kTwoPi / period) * det_cos(phase);
        ref.a_lo = -2.5;
        ref.a_hi = 2.0;
        return ref;
      }
      case LeadProtocol::kLowSpeedSteps:
      case LeadProtocol::kHighSpeedSteps: {
        std::size_t i = 0;
        while (i + 1 < step_t.size() && t >= step_t[i + 1]) ++i;
        ref.v_ref = step_v[i];
        ref.a_lo = -1.5;  // speed changes as a test driver makes them: firm but unhurried
        ref.a_hi = 1.2;
        return ref;
      }
      case LeadProtocol::kDips: {
        ref.v_ref = cruise;
        ref.a_lo = -4.0;
        ref.a_hi = 2.0;
        ref.jerk = 8.0;  // braking is applied firmly, not eased in
        for (const DipPlan& d : dips) {
          const double tau = t - d.t_start;
          if (tau < 0.0 || tau >= d.duration()) continue;
          const double t_down = d.depth / d.decel;
          if (tau < t_down) {
            ref.v_ref = cruise - d.decel * tau;
            ref.a_ff = -d.decel;
          } else if (tau < t_down + d.hold) {
            ref.v_ref = cruise - d.depth;
          } else {
            ref.v_ref = std::min(cruise, cruise - d.depth + d.recover * (tau - t_down - d.hold));
            ref.a_ff = d.recover;
          }
        }
        return ref;
      }
    }
    return ref;
  }

  nlohmann::json params() const {
    switch (protocol) {
      case LeadProtocol::kOscillatory:
        return {{"base_speed_mps", base}, {"amplitude_mps", amp}, {"period_s", period}};
      case LeadProtocol::kLowSpeedSteps:
      case LeadProtocol::kHighSpeedSteps: {
        nlohmann::json steps = nlohmann::json::array();
        for (std::size_t i = 0; i < step_t.size(); ++i) steps.push_back({{"t_s", step_t[i]}, {"speed_mps", step_v[i]}});
        return {{"steps", steps}};
      }
      case LeadProtocol::kDips: {
        nlohmann::json list = nlohmann::json::array();
        for (const DipPlan& d : dips) {
          list.push_back({{"t_s", d.t_start}, {"depth_mps", d.depth}, {"decel_mps2", d.decel}, {"hold_s", d.hold},
                          {"recover_mps2", d.recover}});
        }
        return {{"cruise_speed_mps", cruise}, {"dips", list}};
      }
    }
    return {};
  }
};

// Draws blocks as time advances. Each cycle visits all four protocols in a random order, so every
// protocol recurs through the run (and in each chronological split of a long run) while the
// transitions between protocols vary.
class LeadSchedule {
 public:
  explicit LeadSchedule(Rng& rng) : rng_(rng) {}

  const BlockPlan& at(double t) {
    while (blocks_.empty() || t >= blocks_.back().t1) append();
    while (t >= blocks_[current_].t1) ++current_;
    return blocks_[current_];
  }
  const std::vector<BlockPlan>& blocks() const { return blocks_; }

 private:
  void append() {
    if (order_pos_ == order_.size()) {
      order_ = {LeadProtocol::kOscillatory, LeadProtocol::kLowSpeedSteps, LeadProtocol::kHighSpeedSteps,
                LeadProtocol::kDips};
      for (std::size_t i = order_.size() - 1; i > 0; --i) std::swap(order_[i], order_[rng_.index(i + 1)]);
      order_pos_ = 0;
    }
    BlockPlan b;
    b.protocol = order_[order_pos_++];
    b.t0 = blocks_.empty() ? 0.0 : blocks_.back().t1;
    switch (b.protocol) {
      case LeadProtocol::kOscillatory:
        b.t1 = b.t0 + rng_.uniform(45.0, 75.0);
        b.base = rng_.uniform(20.5, 22.5);
        b.amp = rng_.uniform(2.0, 3.0);
        b.period = rng_.uniform(14.0, 28.0);
        break;
      case LeadProtocol::kLowSpeedSteps:
      case LeadProtocol::kHighSpeedSteps: {
        const bool low = b.protocol == LeadProtocol::kLowSpeedSteps;
        // The low-speed steps reach crawling speeds (2 m/s) so that the data, and every model
        // learned from it, covers the short gaps of stop-and-go traffic that the SUMO ring and
        // dense platoons produce; a learned model is only trustworthy where it has seen data.
        const double lo = low ? 2.0 : 22.0;
        const double hi = low ? 16.0 : 32.0;
        b.t1 = b.t0 + rng_.uniform(45.0, 75.0);
        double t = b.t0;
        double prev = -1.0;
        while (t < b.t1) {
          // A step smaller than 2.5 m/s teaches little; redraw (each try succeeds with p >= 0.5).
          double level = rng_.uniform(lo, hi);
          for (int tries = 0; tries < 64 && std::abs(level - prev) < 2.5; ++tries) level = rng_.uniform(lo, hi);
          b.step_t.push_back(t);
          b.step_v.push_back(level);
          prev = level;
          t += rng_.uniform(10.0, 18.0);  // long enough to settle into steady following
        }
        break;
      }
      case LeadProtocol::kDips: {
        b.t1 = b.t0 + rng_.uniform(40.0, 60.0);
        b.cruise = rng_.uniform(24.0, 30.0);
        double t = b.t0 + rng_.uniform(4.0, 8.0);  // settle at the cruise speed first
        for (;;) {
          DipPlan d;
          d.t_start = t;
          d.depth = rng_.uniform(6.0, 12.0);  // cruise >= 24 m/s, so the low speed stays >= 12 m/s
          d.decel = rng_.uniform(2.0, 3.0);
          d.hold = rng_.uniform(0.5, 3.0);
          d.recover = rng_.uniform(0.8, 1.5);
          if (t + d.duration() + 3.0 > b.t1) break;
          b.dips.push_back(d);
          t += d.duration() + rng_.uniform(8.0, 14.0);
        }
        break;
      }
    }
    blocks_.push_back(std::move(b));
  }

  Rng& rng_;
  std::vector<BlockPlan> blocks_;
  std::size_t current_ = 0;
  std::array<LeadProtocol, 4> order_{};
  std::size_t order_pos_ = 4;
};

class LeadCar {
 public:
  explicit LeadCar(std::uint64_t seed)
      : rng_(seed, kLeadStream), schedule_(rng_), wander_rho_(det_exp(-kDtOut / kWanderCorrS)) {
    vl_ = schedule_.at(0.0).reference(0.0).v_ref;
    wander_next_ = draw_wander(0.0);
  }
  LeadCar(const LeadCar&) = delete;  // schedule_ refers to rng_
  LeadCar& operator=(const LeadCar&) = delete;

  double speed() const { return vl_; }
  double accel() const { return al_; }

  // One integration step: chooses the acceleration for [t, t + dt) and advances the speed.
  // Returns the distance travelled in the step (exact for a constant acceleration).
  double step() {
    const LeadRef ref = schedule_.at(t_).reference(t_);
    const int phase = static_cast<int>(steps_ % kSubsteps);
    if (phase == 0) {
      wander_prev_ = wander_next_;
      wander_next_ = draw_wander(wander_prev_);
    }
    const double wander = wander_prev_ + (wander_next_ - wander_prev_) * (phase / static_cast<double>(kSubsteps));
    const double a_des = std::clamp(ref.a_ff + kLeadKv * (ref.v_ref + wander - vl_), ref.a_lo, ref.a_hi);
    al_ += std::clamp(kLeadKa * (a_des - al_) * kDtSim, -ref.jerk * kDtSim, ref.jerk * kDtSim);
    double v_next = vl_ + al_ * kDtSim;
    if (v_next < 0.0) {  // never reached by the protocols' speeds; keeps the model physical anyway
      v_next = 0.0;
      al_ = 0.0;
    }
    const double distance = 0.5 * (vl_ + v_next) * kDtSim;
    vl_ = v_next;
    ++steps_;
    t_ = static_cast<double>(steps_) * kDtSim;
    return distance;
  }

  std::vector<LeadBlock> blocks(double duration_s) const {
    std::vector<LeadBlock> out;
    for (const BlockPlan& b : schedule_.blocks()) {
      if (b.t0 >= duration_s) break;
      out.push_back({b.protocol, b.t0, std::min(b.t1, duration_s), b.params()});
    }
    return out;
  }

 private:
  Rng rng_;
  LeadSchedule schedule_;
  double draw_wander(double previous) {
    return wander_rho_ * previous + kWanderSd * std::sqrt(1.0 - wander_rho_ * wander_rho_) * rng_.normal();
  }

  double wander_rho_;
  double wander_prev_ = 0.0;
  double wander_next_ = 0.0;
  double vl_ = 0.0;
  double al_ = 0.0;
  double t_ = 0.0;
  long long steps_ = 0;
};

// ---------------------------------------------------------------------------------------------
// The hidden law's pieces. Each is monotone increasing in its argument (see synth.h).

// u / (1 + (u/A)^4)^(1/4): linear near 0 (slope 1), approaches +-A smoothly; derivative
// (1 + x^4)^(-5/4) > 0. Flatter than tanh in the middle, as ACCs are linear in their normal range.
double soft_clip(double u, double limit) {
  const double x = u / limit;
  const double x2 = x * x;
  return u / std::sqrt(std::sqrt(1.0 + x2 * x2));
}

// Smooth minimum; d/da and d/db lie in (0, 1), so it preserves the monotonicity of both inputs.
double smooth_min(double a, double b, double width) {
  const double d = a - b;
  return 0.5 * (a + b - std::sqrt(d * d + width * width));
}

// Initial follower spacing: the one where the command is zero (the law is increasing in s), so the
// run starts at rest in equilibrium rather than with a start-up transient.
double equilibrium_spacing(const HiddenAccLaw& law, double v) {
  double lo = law.s_floor_m;
  double hi = law.eta + law.tau * v + 200.0;
  for (int i = 0; i < 200 && hi - lo > 1e-12; ++i) {
    const double mid = 0.5 * (lo + hi);
    (hidden_law_command(law, mid, v, 0.0) < 0.0 ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

std::size_t row_count(double duration_s) {
  return static_cast<std::size_t>(std::floor(duration_s * kRowsPerSecond + 1e-9));
}

void reserve_rows(Trajectory& tr, std::size_t n) {
  tr.t.reserve(n);
  tr.vl.reserve(n);
  tr.v.reserve(n);
  tr.s.reserve(n);
}

void record(Trajectory& tr, std::size_t k, double vl, double v, double s) {
  // k / 10 (not k * 0.1) is the double nearest to the intended time, so times print exactly.
  tr.t.push_back(static_cast<double>(k) / kRowsPerSecond);
  tr.vl.push_back(vl);
  tr.v.push_back(v);
  tr.s.push_back(s);
}

// The follower under the hidden law, integrated at 0.01 s and recorded every 0.1 s.
void simulate_hidden(const HiddenAccLaw& law, LeadCar& lead, std::size_t rows, Trajectory& out) {
  constexpr double kDtControl = kDtSim * kControlSubsteps;
  const auto delay_ticks = static_cast<std::size_t>(std::floor(law.delay_s / kDtControl + 0.5));
  // Exact discretisation of the first-order lag for a command held over the step.
  const double lag_gain = 1.0 - det_exp(-kDtSim / law.lag_s);
  double v = lead.speed();
  double s = equilibrium_spacing(law, v);
  double a = hidden_law_command(law, s, v, lead.speed() - v);
  std::vector<double> pending(std::max<std::size_t>(delay_ticks, 1), a);  // commands in flight
  std::size_t head = 0;
  double applied = a;
  for (std::size_t k = 0; k < rows; ++k) {
    record(out, k, lead.speed(), v, s);
    if (k + 1 == rows) break;
    for (int i = 0; i < kSubsteps; ++i) {
      if (i % kControlSubsteps == 0) {  // a control tick: sense, compute, queue the command
        const double command = hidden_law_command(law, s, v, lead.speed() - v);
        applied = command;
        if (delay_ticks > 0) {
          applied = pending[head];
          pending[head] = command;
          head = (head + 1) % pending.size();
        }
      }
      a += lag_gain * (applied - a);
      const double lead_distance = lead.step();
      double v_next = v + a * kDtSim;
      if (v_next < 0.0) {
        v_next = 0.0;
        a = std::max(a, 0.0);
      }
      s += lead_distance - 0.5 * (v + v_next) * kDtSim;
      v = v_next;
      if (!(s > 0.0)) {
        // The law is designed never to reach the lead; this is a generator bug, not user input.
        throw std::logic_error("synth: the hidden-law follower reached the lead at t = " +
                               std::to_string(static_cast<double>(k) * kDtOut));
      }
    }
  }
}

// The follower under a known OVRV law, stepped exactly as the evaluator does.
void simulate_ovrv(const OvrvParams& p, LeadCar& lead, std::size_t rows, Trajectory& out) {
  double v = lead.speed();
  double s = p.eta + p.tau * v;
  for (std::size_t k = 0; k < rows; ++k) {
    if (!(s > 0.0)) {
      throw InputError("synth options", 0, "ovrv_law",
                       "the OVRV follower reaches spacing " + std::to_string(s) + " m at t = " +
                           std::to_string(static_cast<double>(k) / kRowsPerSecond) +
                           " s; choose parameters that follow the lead safely");
    }
    const double vl = lead.speed();
    record(out, k, vl, v, s);
    if (k + 1 == rows) break;
    const double a = ovrv_acceleration(p.k1, p.k2, p.eta, p.tau, s, v, vl - v);
    for (int i = 0; i < kSubsteps; ++i) lead.step();
    integrate_step(Integrator::kPaperEuler, kDtOut, a, vl, lead.speed(), s, v);
  }
}

// AR(1) noise with the given marginal sd: x_k = rho x_{k-1} + sd sqrt(1 - rho^2) e_k, started in
// its stationary distribution. GPS errors drift slowly, so they are correlated in time.
class Ar1 {
 public:
  Ar1(double sd, double rho) : sd_(sd), rho_(rho), innovation_(sd * std::sqrt(1.0 - rho * rho)) {}
  double next(Rng& rng) {
    const double e = rng.normal();
    x_ = started_ ? rho_ * x_ + innovation_ * e : sd_ * e;
    started_ = true;
    return x_;
  }

 private:
  double sd_, rho_, innovation_;
  double x_ = 0.0;
  bool started_ = false;
};

Trajectory add_noise(const Trajectory& clean, const SynthOptions& o) {
  Rng rng(o.seed, kNoiseStream + (o.setting == GapSetting::kMin ? 0 : 1));
  const double rho = o.noise_corr_s > 0.0 ? det_exp(-kDtOut / o.noise_corr_s) : 0.0;
  Ar1 lead_noise(o.noise_speed_mps, rho), speed_noise(o.noise_speed_mps, rho), gap_noise(o.noise_spacing_m, rho);
  Trajectory noisy = clean;
  for (std::size_t k = 0; k < noisy.size(); ++k) {
    noisy.vl[k] += lead_noise.next(rng);
    noisy.v[k] += speed_noise.next(rng);
    noisy.s[k] += gap_noise.next(rng);
  }
  return noisy;
}

void check_option(bool ok, const std::string& field, const std::string& message) {
  if (!ok) throw InputError("synth options", 0, field, message);
}

void validate(const SynthOptions& o) {
  check_option(std::isfinite(o.duration_s) && o.duration_s >= 1.0 && o.duration_s <= 86400.0, "duration_s",
               "must be between 1 s and 86400 s (one day)");
  check_option(std::isfinite(o.noise_speed_mps) && o.noise_speed_mps >= 0.0 && o.noise_speed_mps <= 10.0,
               "noise_speed_mps", "must be between 0 and 10 m/s");
  check_option(std::isfinite(o.noise_spacing_m) && o.noise_spacing_m >= 0.0 && o.noise_spacing_m <= 10.0,
               "noise_spacing_m", "must be between 0 and 10 m");
  check_option(std::isfinite(o.noise_corr_s) && o.noise_corr_s >= 0.0 && o.noise_corr_s <= 3600.0,
               "noise_corr_s", "must be between 0 (white noise) and 3600 s");
  if (o.ovrv_law) {
    const OvrvParams& p = *o.ovrv_law;
    check_option(std::isfinite(p.k1) && std::isfinite(p.k2) && std::isfinite(p.eta) && std::isfinite(p.tau),
                 "ovrv_law", "parameters must be finite");
  }
}

nlohmann::json summary_json(const TrackSummary& t) {
  return {{"rows", t.rows},
          {"duration_s", t.duration_s},
          {"spacing_mean_m", t.spacing_mean_m},
          {"spacing_min_m", t.spacing_min_m},
          {"spacing_max_m", t.spacing_max_m},
          {"speed_mean_mps", t.speed_mean_mps},
          {"accel_sd_mps2", t.accel_sd_mps2},
          {"median_time_gap_s", t.median_time_gap_s}};
}

}  // namespace

std::string to_string(GapSetting setting) { return setting == GapSetting::kMin ? "min" : "max"; }

GapSetting parse_gap_setting(const std::string& name) {
  if (name == "min") return GapSetting::kMin;
  if (name == "max") return GapSetting::kMax;
  throw InputError("gap setting '" + name + "' is not known: use 'min' (short time gap) or 'max' (long)");
}

std::string to_string(LeadProtocol protocol) {
  switch (protocol) {
    case LeadProtocol::kOscillatory:
      return "oscillatory";
    case LeadProtocol::kLowSpeedSteps:
      return "low_speed_steps";
    case LeadProtocol::kHighSpeedSteps:
      return "high_speed_steps";
    case LeadProtocol::kDips:
      return "dips";
  }
  return "unknown";
}

HiddenAccLaw hidden_law(GapSetting setting) {
  HiddenAccLaw law;  // delay, lag, limits and cruise are the vehicle's, the same in both settings
  if (setting == GapSetting::kMin) {
    // Short gap: stiff gap keeping and strong damping, as commercial ACCs at their closest setting.
    law.tau = 1.0;
    law.eta = 3.5;
    law.k1 = 0.10;
    law.k2 = 0.50;
    law.gap_soft_m = 10.0;
    law.close_gain_m = 6.0;
    law.c_closing = 0.8;
  } else {
    // Long gap: softer gains (the paper's calibrated OVRV gains are lower at the maximum setting).
    law.tau = 2.1;
    law.eta = 4.5;
    law.k1 = 0.05;
    law.k2 = 0.32;
    law.gap_soft_m = 20.0;
    law.close_gain_m = 12.0;
    law.c_closing = 0.5;
  }
  return law;
}

double hidden_law_command(const HiddenAccLaw& law, double s, double v, double r) {
  const double e = s - law.eta - law.tau * v;
  double g = 0.0;
  if (e >= 0.0) {
    const double q = e / law.gap_soft_m;
    g = e / std::sqrt(1.0 + q * q);
  } else {
    g = e * (1.0 - e / law.close_gain_m);  // e (1 + |e|/close_gain_m)
  }
  const double closing = r < 0.0 ? r : 0.0;
  const double s_eff = std::max(s, law.s_floor_m);
  const double u_follow = law.k1 * g + law.k2 * r - law.c_closing * closing * closing / (2.0 * s_eff);
  const double u_cruise = law.k_cruise * (law.v_set - v);
  // Clip last, so the limits hold strictly whatever the smooth min does.
  const double u = smooth_min(u_follow, u_cruise, law.smooth_min_width);
  return soft_clip(u, u >= 0.0 ? law.a_max : law.b_max);
}

nlohmann::json hidden_law_json(const HiddenAccLaw& law) {
  return {{"tau_s", law.tau},
          {"eta_m", law.eta},
          {"k1_per_s2", law.k1},
          {"k2_per_s", law.k2},
          {"gap_soft_m", law.gap_soft_m},
          {"close_gain_m", law.close_gain_m},
          {"c_closing", law.c_closing},
          {"s_floor_m", law.s_floor_m},
          {"a_max_mps2", law.a_max},
          {"b_max_mps2", law.b_max},
          {"v_set_mps", law.v_set},
          {"k_cruise_per_s", law.k_cruise},
          {"smooth_min_width_mps2", law.smooth_min_width},
          {"delay_s", law.delay_s},
          {"lag_s", law.lag_s}};
}

SynthResult generate_synth(const SynthOptions& options) {
  validate(options);
  const std::size_t rows = row_count(options.duration_s);
  SynthResult result;
  Trajectory& clean = result.clean;
  const std::string law_name = options.ovrv_law ? std::string("ovrv") : to_string(options.setting) + "_gap";
  clean.source = "synth:" + law_name + ":seed=" + std::to_string(options.seed);
  clean.dt = kDtOut;
  reserve_rows(clean, rows);

  LeadCar lead(options.seed);  // depends on the seed only: both settings see the same lead
  nlohmann::json follower;
  if (options.ovrv_law) {
    simulate_ovrv(*options.ovrv_law, lead, rows, clean);
    const OvrvParams& p = *options.ovrv_law;
    follower = {{"law", "ovrv"},
                {"params", {{"k1", p.k1}, {"k2", p.k2}, {"eta", p.eta}, {"tau", p.tau}}},
                {"integrator", "paper"},  // racer::to_string(kPaperEuler); eval/ is not linked into data/
                {"dt_s", kDtOut}};
  } else {
    const HiddenAccLaw law = hidden_law(options.setting);
    simulate_hidden(law, lead, rows, clean);
    follower = {{"law", "hidden"},
                {"formula",
                 "e = s - eta - tau v; g = e/sqrt(1+(e/gap_soft)^2) (e>=0), e(1+|e|/close_gain) (e<0); "
                 "u_follow = k1 g + k2 r - c_closing min(r,0)^2/(2 max(s,s_floor)); "
                 "u = smooth_min(u_follow, k_cruise (v_set - v)); command = u/(1+(u/A)^4)^(1/4), "
                 "A = a_max or b_max; applied after delay_s through a first-order lag lag_s"},
                {"params", hidden_law_json(law)},
                {"dt_sim_s", kDtSim},
                {"control_period_s", kDtSim * kControlSubsteps}};
  }
  result.blocks = lead.blocks(static_cast<double>(rows) / kRowsPerSecond);
  result.trajectory = options.noise ? add_noise(clean, options) : clean;
  if (options.noise) result.trajectory.source = clean.source + ":noisy";

  nlohmann::json blocks = nlohmann::json::array();
  for (const LeadBlock& b : result.blocks) {
    blocks.push_back({{"protocol", to_string(b.protocol)},
                      {"t_begin_s", b.t_begin_s},
                      {"t_end_s", b.t_end_s},
                      {"params", b.params}});
  }
  result.meta = {
      {"generator", "racer synth"},
      {"format_version", 1},
      {"seed", options.seed},
      {"setting", to_string(options.setting)},
      {"duration_s", options.duration_s},
      {"rows", rows},
      {"dt_s", kDtOut},
      {"follower", follower},
      {"lead",
       {{"driver", {{"kv_per_s", kLeadKv}, {"ka_per_s", kLeadKa}, {"wander_sd_mps", kWanderSd},
                    {"wander_corr_s", kWanderCorrS}}},
        {"blocks", blocks}}},
      {"noise",
       {{"enabled", options.noise},
        {"model", "AR(1) per recorded column, stationary from the first row"},
        {"speed_sd_mps", options.noise_speed_mps},
        {"spacing_sd_m", options.noise_spacing_m},
        {"corr_s", options.noise_corr_s}}},
      {"clean_summary", summary_json(summarize_track(clean))},
  };
  return result;
}

TrackSummary summarize_track(const Trajectory& tr) {
  TrackSummary out;
  out.rows = tr.size();
  const double nan = std::nan("");
  if (out.rows == 0) {
    out.spacing_mean_m = out.spacing_min_m = out.spacing_max_m = out.speed_mean_mps = nan;
    out.accel_sd_mps2 = out.median_time_gap_s = nan;
    return out;
  }
  out.duration_s = static_cast<double>(out.rows - 1) * tr.dt;
  double s_sum = 0.0, v_sum = 0.0;
  out.spacing_min_m = tr.s[0];
  out.spacing_max_m = tr.s[0];
  std::vector<double> gaps;
  gaps.reserve(out.rows);
  for (std::size_t k = 0; k < out.rows; ++k) {
    s_sum += tr.s[k];
    v_sum += tr.v[k];
    out.spacing_min_m = std::min(out.spacing_min_m, tr.s[k]);
    out.spacing_max_m = std::max(out.spacing_max_m, tr.s[k]);
    if (tr.v[k] > 1.0) gaps.push_back(tr.s[k] / tr.v[k]);  // a time gap means little near standstill
  }
  out.spacing_mean_m = s_sum / static_cast<double>(out.rows);
  out.speed_mean_mps = v_sum / static_cast<double>(out.rows);

  out.accel_sd_mps2 = nan;
  if (out.rows >= 3) {
    const std::size_t m = out.rows - 1;
    double mean = 0.0;
    for (std::size_t k = 0; k < m; ++k) mean += (tr.v[k + 1] - tr.v[k]) / tr.dt;
    mean /= static_cast<double>(m);
    double ss = 0.0;
    for (std::size_t k = 0; k < m; ++k) {
      const double d = (tr.v[k + 1] - tr.v[k]) / tr.dt - mean;
      ss += d * d;
    }
    out.accel_sd_mps2 = std::sqrt(ss / static_cast<double>(m - 1));
  }

  out.median_time_gap_s = nan;
  if (!gaps.empty()) {
    const std::size_t mid = gaps.size() / 2;
    std::nth_element(gaps.begin(), gaps.begin() + static_cast<std::ptrdiff_t>(mid), gaps.end());
    double median = gaps[mid];
    if (gaps.size() % 2 == 0) {
      median = 0.5 * (median + *std::max_element(gaps.begin(), gaps.begin() + static_cast<std::ptrdiff_t>(mid)));
    }
    out.median_time_gap_s = median;
  }
  return out;
}

}  // namespace racer
