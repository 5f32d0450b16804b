#include "certify/fp32_path.h"

#include <algorithm>
#include <cmath>
#include <iterator>

#include "certify/counterexample_search.h"

namespace racer {
namespace {

constexpr int kSteps = 32;               // neighbouring pairs per run
constexpr double kRelativeStep = 0x1p-20;  // ~1e-6 of the coordinate: a few fp32 ulps of its z-score

struct Coordinate {
  const char* name;
  double CfState::*member;
  double sign;  // +1: the command must not decrease as it grows; -1: must not increase
};
constexpr Coordinate kCoordinates[] = {{"v", &CfState::v, -1.0}, {"s", &CfState::s, +1.0}, {"vl", &CfState::vl, +1.0}};

bool rational_by_construction(const NetSpec& spec) { return spec.monotone && !spec.seq_sees_current; }

}  // namespace

Fp32PathVerdict check_fp32_path(const NetModel& net, const StateBox& box, HistoryClaim claim, int samples,
                                std::uint64_t seed) {
  // A double network is checked through the fp32 twin every model file loads as.
  std::optional<NetModel> twin;
  if (net.precision() == NetPrecision::kDouble) twin.emplace(net.kind(), net.spec(), net.weights(), NetPrecision::kFloat);
  const NetModel& run = twin ? *twin : net;
  const bool claimed = rational_by_construction(net.spec()) && run.precision() == NetPrecision::kFloat;

  const int n = net.history_length();
  const auto un = static_cast<std::size_t>(n);
  const auto count = static_cast<std::size_t>(std::max(samples, 1));
  const std::vector<CfState> windows = sample_windows(box, claim, n, count, seed ^ 0xf932f932);

  Fp32PathVerdict verdict;
  verdict.pairs = count * std::size(kCoordinates) * kSteps;
  double worst = 0;
  std::vector<CfState> runs(count * (kSteps + 1) * un);
  std::vector<double> a(count * (kSteps + 1));
  for (const Coordinate& c : kCoordinates) {
    // Each window's current row moved in kSteps steps along c, the history held.
    for (std::size_t i = 0; i < count; ++i) {
      const CfState* w = &windows[i * un];
      const double x0 = w[n - 1].*c.member;
      const double h = kRelativeStep * std::max(1.0, std::abs(x0));
      for (int j = 0; j <= kSteps; ++j) {
        CfState* out = &runs[(i * (kSteps + 1) + static_cast<std::size_t>(j)) * un];
        std::copy_n(w, un, out);
        out[n - 1].*c.member = x0 + j * h;
      }
    }
    run.acceleration_batch(runs, a);
    for (std::size_t i = 0; i < count; ++i)
      for (int j = 0; j < kSteps; ++j) {
        const std::size_t k = i * (kSteps + 1) + static_cast<std::size_t>(j);
        const double wrong = c.sign > 0 ? a[k] - a[k + 1] : a[k + 1] - a[k];  // > 0: against the sign
        if (!(wrong > worst)) continue;
        worst = wrong;
        Fp32Counterexample ce;
        ce.coordinate = c.name;
        for (std::size_t r = 0; r < un; ++r) {
          const CfState& st = runs[k * un + r];
          ce.window.push_back({st.s, st.v, st.vl});
        }
        ce.from = runs[k * un + un - 1].*c.member;
        ce.to = runs[(k + 1) * un + un - 1].*c.member;
        ce.a_from = a[k];
        ce.a_to = a[k + 1];
        verdict.counterexample = std::move(ce);
      }
  }
  verdict.worst_wrong_way = worst;
  // A network with the sign pattern whose fp32 command steps against a sign is refuted on its fp32
  // path (that is the function that drives): with the monotone kernels it would mean the
  // construction broke. Other networks' wrong-way steps are rounding the claim leaves out.
  const bool pattern = rational_by_construction(net.spec());
  if (pattern && worst > 0) {
    verdict.status = Fp32PathVerdict::kRefuted;
  } else {
    verdict.status = claimed ? Fp32PathVerdict::kProved : Fp32PathVerdict::kNotClaimed;
  }
  if (claimed && verdict.status == Fp32PathVerdict::kRefuted) {
    verdict.argument = "the sign pattern and the monotone kernels should make the fp32 command rational, but a pair of "
                       "states steps against a sign: an operation on the path is not monotone as rounded (a bug)";
  } else if (claimed) {
    verdict.argument = "rational by construction in fp32 too: the sign-constrained X_phy path runs on operations monotone "
                       "as rounded (fp32 z-scores, fma chains from the bias, the monotone tanh of "
                       "runtime/monotone_tanh.h), so the command is non-increasing in v and non-decreasing in s and "
                       "in the leader's speed exactly, for any state and history";
  } else if (pattern) {
    verdict.argument = "the sign pattern holds, but these fp32 kernels use Eigen's approximate tanh, whose rounding is "
                       "not monotone: the fp32 path is not covered by the construction";
  } else {
    verdict.argument = "not claimed: the signs are proved for the double network; fp32 rounding of its mixed-sign sums "
                       "can move the command against a sign by a few ulps (worst_wrong_way: what the search saw)";
  }
  return verdict;
}

}  // namespace racer
