#pragma once
// Adam (Kingma & Ba 2015) exactly as torch.optim.Adam computes it with default settings
// (no weight decay, no amsgrad), so a learning rate means what it means in the reference:
//   m = b1 m + (1-b1) g;  v = b2 v + (1-b2) g^2;  t += 1
//   p -= (lr / (1 - b1^t)) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)
// Its whole state (t, m, v) is public so a checkpoint can store and restore it bit for bit.
#include <cstdint>

#include <Eigen/Core>

namespace racer {

struct AdamConfig {
  double lr = 1e-3;
  double beta1 = 0.9;
  double beta2 = 0.999;
  double eps = 1e-8;
};

struct AdamState {
  std::int64_t t = 0;
  Eigen::VectorXd m, v;
};

class Adam {
 public:
  Adam(AdamConfig config, Eigen::Index n);
  // One step on `params` with gradient `grad` (same size).
  void step(Eigen::VectorXd& params, const Eigen::VectorXd& grad);

  const AdamConfig& config() const { return config_; }
  const AdamState& state() const { return state_; }
  // Throws std::invalid_argument if the vectors do not have the optimiser's size.
  void set_state(AdamState state);

 private:
  AdamConfig config_;
  AdamState state_;
};

}  // namespace racer
