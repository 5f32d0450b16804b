#pragma once
// Initial weights as PyTorch draws them for the reference's nn.LSTM + nn.Linear layers, so our
// training starts from the same distribution the reference's numbers come from:
//   LSTM: every W_ih, W_hh entry ~ U(-1/sqrt(H), 1/sqrt(H)); PyTorch has two biases (b_ih, b_hh)
//         drawn the same way and adds them, so our single b is drawn as the sum of two such draws.
//   Linear(fan_in -> out): weight and bias ~ U(-1/sqrt(fan_in), 1/sqrt(fan_in)) (kaiming_uniform
//         with a = sqrt(5) reduces to this bound).
#include "models/net_spec.h"
#include "common/rng.h"

namespace racer {

NetWeights init_weights(const NetSpec& spec, SeededRng& rng);

}  // namespace racer
