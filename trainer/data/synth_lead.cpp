#include "data/synth_lead.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <utility>

// Fused multiply-adds round differently from a multiply then an add. GCC does not contract in ISO
// C++ mode (-std=c++20); Clang does unless told not to, here.
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#endif

namespace racer::synth {
namespace {

// The lead's random stream of a seed (the noise has its own, synth.cpp).
constexpr std::uint64_t kLeadStream = 0x4C454144ULL;  // "LEAD"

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

}  // namespace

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

LeadCar::LeadCar(std::uint64_t seed)
    : rng_(seed, kLeadStream),
      schedule_(std::make_unique<LeadSchedule>(rng_)),
      wander_rho_(det_exp(-kDtOut / kWanderCorrS)) {
  vl_ = schedule_->at(0.0).reference(0.0).v_ref;
  wander_next_ = draw_wander(0.0);
}

LeadCar::~LeadCar() = default;

double LeadCar::step() {
  const LeadRef ref = schedule_->at(t_).reference(t_);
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

std::vector<LeadBlock> LeadCar::blocks(double duration_s) const {
  std::vector<LeadBlock> out;
  for (const BlockPlan& b : schedule_->blocks()) {
    if (b.t0 >= duration_s) break;
    out.push_back({b.protocol, b.t0, std::min(b.t1, duration_s), b.params()});
  }
  return out;
}

nlohmann::json LeadCar::driver_json() {
  return {{"kv_per_s", kLeadKv}, {"ka_per_s", kLeadKa}, {"wander_sd_mps", kWanderSd}, {"wander_corr_s", kWanderCorrS}};
}

double LeadCar::draw_wander(double previous) {
  return wander_rho_ * previous + kWanderSd * std::sqrt(1.0 - wander_rho_ * wander_rho_) * rng_.normal();
}

}  // namespace racer::synth
