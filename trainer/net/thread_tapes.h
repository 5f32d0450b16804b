#pragma once
// One autodiff tape per thread, scalar type and use, reused across calls: after the first batch of
// a given shape the whole forward + reverse pass runs without heap allocation, and every function
// that records the network (net_loss, net_predict, net_input_derivatives) is thread-safe.
// Training steps and gradient-free evaluations get separate tapes because their batch sizes differ
// (64 vs thousands): sharing one would reallocate every node's matrices twice per epoch.
#include "autodiff/tape.h"

namespace racer {

enum class TapeUse { kGradient, kEvaluate };

// The calling thread's tape for `use`, cleared (S = float or double).
template <class S>
ad::Tape<S>& thread_tape(TapeUse use);

// The tapes keep their largest graph for reuse; this frees the calling thread's (e.g. the
// training tapes before the test analysis, so the two phases' peaks do not add up).
void release_thread_tapes();

}  // namespace racer
