#pragma once
// The one interface every car-following model implements, physical or learned. Evaluators,
// reports and the SUMO controller take any CarFollowingModel, so a new model is one class plus its
// registration in the model file (runtime/model_file.h) and nothing else changes.
// In the spirit of SUMO's MSCFModel_* family: one small class per model.
#include <memory>
#include <span>
#include <string>

#include <nlohmann/json.hpp>

namespace racer {

// The follower's physical state at one instant. The relative speed is derived, never stored, so
// it cannot disagree with the speeds.
struct CfState {
  double s = 0.0;   // spacing (bumper to bumper), m
  double v = 0.0;   // follower speed, m/s
  double vl = 0.0;  // leader speed, m/s
  double r() const { return vl - v; }
};

class CarFollowingModel {
 public:
  virtual ~CarFollowingModel() = default;

  // Registered kind in the model file: "ovrv", "idm", "gipps", "nn", "pinn", "racer", ...
  virtual std::string kind() const = 0;

  // How many states (the current one included) acceleration() reads. 1 for memoryless laws.
  virtual int history_length() const { return 1; }

  // history: oldest first, the current state last; exactly history_length() entries.
  virtual double acceleration(std::span<const CfState> history) const = 0;

  // Batched form for many vehicles (the SUMO controller makes one call per step).
  // histories holds out.size() consecutive blocks of history_length() states each.
  virtual void acceleration_batch(std::span<const CfState> histories, std::span<double> out) const {
    const std::size_t h = static_cast<std::size_t>(history_length());
    for (std::size_t i = 0; i < out.size(); ++i) out[i] = acceleration(histories.subspan(i * h, h));
  }

  // Model parameters (or weights) as stored in the model file's "params" object.
  virtual nlohmann::json params_json() const = 0;

  virtual std::unique_ptr<CarFollowingModel> clone() const = 0;
};

}  // namespace racer
