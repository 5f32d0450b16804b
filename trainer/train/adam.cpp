#include "train/adam.h"

#include <cmath>
#include <stdexcept>

namespace racer {

Adam::Adam(AdamConfig config, Eigen::Index n) : config_(config) {
  state_.m = Eigen::VectorXd::Zero(n);
  state_.v = Eigen::VectorXd::Zero(n);
}

void Adam::step(Eigen::VectorXd& params, const Eigen::VectorXd& grad) {
  if (params.size() != state_.m.size() || grad.size() != state_.m.size()) {
    throw std::invalid_argument("Adam::step: parameter or gradient size differs from the optimiser's");
  }
  const AdamConfig& c = config_;
  state_.t += 1;
  const double t = static_cast<double>(state_.t);
  state_.m = c.beta1 * state_.m + (1.0 - c.beta1) * grad;
  state_.v = c.beta2 * state_.v + (1.0 - c.beta2) * grad.cwiseProduct(grad);
  const double step_size = c.lr / (1.0 - std::pow(c.beta1, t));
  const double bias2_sqrt = std::sqrt(1.0 - std::pow(c.beta2, t));
  params.array() -= step_size * state_.m.array() / (state_.v.array().sqrt() / bias2_sqrt + c.eps);
}

void Adam::set_state(AdamState state) {
  if (state.m.size() != state_.m.size() || state.v.size() != state_.m.size() || state.t < 0) {
    throw std::invalid_argument("Adam::set_state: state does not fit this optimiser");
  }
  state_ = std::move(state);
}

}  // namespace racer
