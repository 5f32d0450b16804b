#pragma once
// The lead car of the synthetic test track (synth.h): a speed reference per protocol block (the
// four protocols of Gunter et al. 2020, cycled in a random order), tracked by a jerk-limited
// second-order driver with a slow random wander, integrated on the track's clock.
#include <cstdint>
#include <memory>
#include <vector>

#include <nlohmann/json.hpp>

#include "data/deterministic.h"
#include "data/synth.h"

namespace racer::synth {

// The track's clock: integration step, steps per recorded row (10 Hz rows).
inline constexpr double kDtSim = 0.01;  // s
inline constexpr int kSubsteps = 10;
inline constexpr double kDtOut = kDtSim * kSubsteps;
inline constexpr double kRowsPerSecond = 10.0;

class LeadSchedule;  // the protocol blocks, drawn as time advances

class LeadCar {
 public:
  explicit LeadCar(std::uint64_t seed);  // the lead's random stream of this seed
  ~LeadCar();
  LeadCar(const LeadCar&) = delete;  // the schedule draws from rng_
  LeadCar& operator=(const LeadCar&) = delete;

  double speed() const { return vl_; }
  double accel() const { return al_; }

  // One integration step: chooses the acceleration for [t, t + dt) and advances the speed.
  // Returns the distance travelled in the step (exact for a constant acceleration).
  double step();

  // The protocol blocks that start before duration_s, for the record.
  std::vector<LeadBlock> blocks(double duration_s) const;
  // The driver's gains and wander, for the record.
  static nlohmann::json driver_json();

 private:
  double draw_wander(double previous);

  Rng rng_;
  std::unique_ptr<LeadSchedule> schedule_;
  double wander_rho_;
  double wander_prev_ = 0.0;
  double wander_next_ = 0.0;
  double vl_ = 0.0;
  double al_ = 0.0;
  double t_ = 0.0;
  long long steps_ = 0;
};

}  // namespace racer::synth
