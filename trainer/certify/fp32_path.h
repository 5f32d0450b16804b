#pragma once
// certify's check of the fp32 path: the network as SUMO and evaluate run it (runtime/net_kernels.h),
// whose rounding the interval proof of the double network does not see.
//
// The claim, for a network rational by its sign pattern (models/net_monotone.h: monotone and
// past-only, so the current state reaches the command only through the sign-constrained X_phy path):
// every operation on that path is monotone AS ROUNDED. The inputs are z-scored and rounded to fp32
// (monotone), each dense sum is a chain of fmas from the bias (monotone in each input, in the
// direction of its weight's sign, which rounding to fp32 keeps), the activation is
// kernels::monotone_tanh (monotone over every float, tests/runtime/test_monotone_tanh.cpp), and the
// double head and blend above it are compositions of min, max and monotone terms. So the fp32
// command is non-increasing in v (leader speed held) and non-decreasing in s and in the leader's
// speed vl, exactly, for any state and history: by construction, not by computation.
//
// The search, for every network: sampled (state, history) windows of the claim, and from each a
// run of 33 states 1e-6 apart (relative) in one coordinate, the fp32 commands compared step by
// step; a step against the sign is a concrete counterexample. It refutes a broken construction
// (e.g. Eigen's approximate tanh, NetPrecision::kFloatApproxTanh), and for other networks it
// measures how far rounding moves their command the wrong way (not claimed: mixed-sign sums cancel).
// The coordinates are the runtime's own (s, v, vl): moving v at fixed r would change r = vl - v by
// rounding, which is not the command's doing.
#include <cstdint>

#include "certify/certify.h"
#include "runtime/net_model.h"

namespace racer {

// net: the network as it runs (a double one is checked through its fp32 twin).
Fp32PathVerdict check_fp32_path(const NetModel& net, const StateBox& box, HistoryClaim claim, int samples,
                                std::uint64_t seed);

}  // namespace racer
