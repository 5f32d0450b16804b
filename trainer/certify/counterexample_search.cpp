#include "certify/counterexample_search.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "certify/certify.h"
#include "certify/net_bounds.h"
#include "runtime/net_model.h"
#include "net/net_eval.h"
#include "common/rng.h"

namespace racer {
namespace {

constexpr double kDt = 0.1;  // s, the data's step
constexpr int kRefineKeep = 4, kRefineTries = 32, kRefineRounds = 10;

double normal(SeededRng& rng) {
  const double u1 = std::max(rng.uniform(), 1e-300), u2 = rng.uniform();
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
}

double pick(SeededRng& rng, double lo, double hi) { return lo == hi ? lo : rng.uniform(lo, hi); }

void clip_into(const StateBox& box, CfState& st) {
  st.s = std::clamp(st.s, box.lo[0], box.hi[0]);
  st.v = std::clamp(st.v, box.lo[1], box.hi[1]);
  st.vl = st.v + std::clamp(st.vl - st.v, box.lo[2], box.hi[2]);
}

class Generator {
 public:
  Generator(const StateBox& box, HistoryClaim claim, int window, std::uint64_t seed)
      : box_(box), claim_(claim), n_(window), rng_(seed) {}

  // Whether draw(style) gives a physical history (stationary or integrated), not arbitrary rows.
  bool physical(int style) const { return style % (claim_ == HistoryClaim::kAny ? 4 : 3) != 3; }

  // A fresh window; style cycles through the history kinds.
  void draw(int style, CfState* out) {
    CfState cur;
    cur.s = pick(rng_, box_.lo[0], box_.hi[0]);
    cur.v = pick(rng_, box_.lo[1], box_.hi[1]);
    cur.vl = cur.v + pick(rng_, box_.lo[2], box_.hi[2]);
    out[n_ - 1] = cur;
    const int kinds = claim_ == HistoryClaim::kAny ? 4 : 3;
    switch (style % kinds) {
      case 0:  // stationary
        for (int k = 0; k + 1 < n_; ++k) out[k] = cur;
        break;
      case 1:
      case 2: {  // physical: integrate backwards with random accelerations
        const double amp = style % kinds == 1 ? 1.0 : 3.0;
        for (int k = n_ - 2; k >= 0; --k) {
          CfState p;
          p.v = std::max(0.0, out[k + 1].v - amp * rng_.uniform(-1, 1) * kDt);
          p.vl = std::max(0.0, out[k + 1].vl - amp * rng_.uniform(-1, 1) * kDt);
          p.s = out[k + 1].s - (p.vl - p.v) * kDt;
          if (claim_ == HistoryClaim::kBox) clip_into(box_, p);
          out[k] = p;
        }
        break;
      }
      default:  // any history: rows from a wide range around the box
        for (int k = 0; k + 1 < n_; ++k) {
          const double ws = box_.hi[0] - box_.lo[0] + 10, wv = box_.hi[1] - box_.lo[1] + 10,
                       wr = box_.hi[2] - box_.lo[2] + 10;
          out[k].s = rng_.uniform(box_.lo[0] - 0.5 * ws, box_.hi[0] + 0.5 * ws);
          out[k].v = rng_.uniform(box_.lo[1] - 0.5 * wv, box_.hi[1] + 0.5 * wv);
          out[k].vl = out[k].v + rng_.uniform(box_.lo[2] - 0.5 * wr, box_.hi[2] + 0.5 * wr);
        }
        break;
    }
  }

  // A perturbation of `in` at relative scale sigma: the current state moves (staying in the box),
  // the history moves with it plus its own noise.
  // noisy == false keeps a physical history near-physical (the rows only shift with the state).
  void perturb(const CfState* in, double sigma, bool noisy, CfState* out) {
    const double noise = noisy ? 0.2 * sigma : 0.0;
    const double ws = box_.hi[0] - box_.lo[0], wv = box_.hi[1] - box_.lo[1], wr = box_.hi[2] - box_.lo[2];
    CfState cur = in[n_ - 1];
    const double r0 = cur.r();
    cur.s = std::clamp(cur.s + sigma * ws * normal(rng_), box_.lo[0], box_.hi[0]);
    cur.v = std::clamp(cur.v + sigma * wv * normal(rng_), box_.lo[1], box_.hi[1]);
    cur.vl = cur.v + std::clamp(r0 + sigma * wr * normal(rng_), box_.lo[2], box_.hi[2]);
    const CfState& old = in[n_ - 1];
    const double ds = cur.s - old.s, dv = cur.v - old.v, dvl = cur.vl - old.vl;
    for (int k = 0; k + 1 < n_; ++k) {
      CfState p = in[k];
      p.s += ds + noise * ws * normal(rng_);
      p.v += dv + noise * wv * normal(rng_);
      p.vl += dvl + noise * wv * normal(rng_);
      if (!noisy) {  // a physical history keeps non-negative speeds
        p.v = std::max(0.0, p.v);
        p.vl = std::max(0.0, p.vl);
      }
      // Last, so nothing moves a row of a --history box counterexample back out of the box.
      if (claim_ == HistoryClaim::kBox) clip_into(box_, p);
      out[k] = p;
    }
    out[n_ - 1] = cur;
  }

 private:
  StateBox box_;
  HistoryClaim claim_;
  int n_;
  SeededRng rng_;
};

// The network's inputs for windows of history_length() states each: rows [s, v, vl, r] oldest
// first, X_phy = (v, s, r) of the last one.
NetBatch window_batch(const NetSpec& spec, const std::vector<CfState>& windows) {
  const auto n = static_cast<std::size_t>(spec.history_length());
  const auto B = static_cast<Eigen::Index>(windows.size() / n);
  NetBatch batch;
  batch.seq.resize(B, static_cast<Eigen::Index>(n) * NetSpec::kSeqFeatures);
  batch.phy.resize(B, NetSpec::kPhyFeatures);
  for (Eigen::Index b = 0; b < B; ++b) {
    for (std::size_t k = 0; k < n; ++k) {
      const CfState& st = windows[static_cast<std::size_t>(b) * n + k];
      const auto c = static_cast<Eigen::Index>(k) * NetSpec::kSeqFeatures;
      batch.seq(b, c) = st.s;
      batch.seq(b, c + 1) = st.v;
      batch.seq(b, c + 2) = st.vl;
      batch.seq(b, c + 3) = st.r();
    }
    const CfState& cur = windows[static_cast<std::size_t>(b) * n + n - 1];
    batch.phy(b, 0) = cur.v;
    batch.phy(b, 1) = cur.s;
    batch.phy(b, 2) = cur.r();
  }
  return batch;
}

constexpr double kFdStep = 1e-3;  // physical units; the network varies on the scale of its stds

// The derivative of the model's acceleration along `direction` (0 v, 1 s, 2 r) at the window's
// current state, by central differences. total: the runtime model with its current row moved
// (X_phy and, when the LSTM sees it, the window row); phy: the trainer's network with X_phy moved
// alone when the LSTM also reads the current row (the runtime cannot separate the two).
double finite_difference(const CarFollowingModel& model, const std::vector<CfState>& window, int direction,
                         int derivative, std::string* method) {
  const auto* net = dynamic_cast<const NetModel*>(&model);
  auto moved = [&](double h) {
    std::vector<CfState> w = window;
    CfState& c = w.back();
    if (direction == 0) {
      c.v += h;
      c.vl += h;
    } else if (direction == 1) {
      c.s += h;
    } else {
      c.vl += h;
    }
    return w;
  };
  if (net != nullptr && derivative == kPhyDerivative && net->spec().seq_sees_current) {
    *method = "central difference of the network (net_predict) with X_phy moved alone, step 1e-3";
    std::vector<CfState> twice = window;
    twice.insert(twice.end(), window.begin(), window.end());
    NetBatch batch = window_batch(net->spec(), twice);
    batch.phy(0, direction) += kFdStep;  // X_phy is (v, s, r): the directions' order
    batch.phy(1, direction) += -kFdStep;
    const Eigen::VectorXd a = net_predict(net->spec(), net->weights(), batch);
    return (a(0) - a(1)) / (2 * kFdStep);
  }
  *method = "central difference of the runtime model's acceleration with the current state moved, step 1e-3";
  const auto plus = moved(kFdStep), minus = moved(-kFdStep);
  return (model.acceleration(plus) - model.acceleration(minus)) / (2 * kFdStep);
}

void draw_windows(Generator& gen, std::size_t count, int window, std::vector<CfState>& out) {
  out.resize(count * static_cast<std::size_t>(window));
  for (std::size_t i = 0; i < count; ++i) gen.draw(static_cast<int>(i), &out[i * static_cast<std::size_t>(window)]);
}

}  // namespace

std::vector<CfState> sample_windows(const StateBox& box, HistoryClaim claim, int window, std::size_t count,
                                    std::uint64_t seed) {
  Generator gen(box, claim, window, seed);
  std::vector<CfState> windows;
  draw_windows(gen, count, window, windows);
  return windows;
}

Counterexample make_counterexample(const CarFollowingModel& model, const std::vector<CfState>& window, int direction,
                                   int derivative, double exact) {
  Counterexample ce;
  const CfState& c = window.back();
  ce.s = c.s;
  ce.v = c.v;
  ce.r = c.r();
  for (const auto& st : window) ce.window.push_back({st.s, st.v, st.vl});
  ce.derivative = exact;
  ce.fd_derivative = finite_difference(model, window, direction, derivative, &ce.fd_method);
  ce.fd_agrees = violation(direction, ce.fd_derivative) > 0;
  return ce;
}

double violation(int direction, double d) { return direction == 0 ? d : -d; }

Eigen::MatrixXd window_derivatives(const NetSpec& spec, const NetWeights& weights, const std::vector<CfState>& windows,
                                   int derivative) {
  return net_input_derivatives(spec, weights, window_batch(spec, windows),
                               derivative == kTotalDerivative ? InputDerivative::kTotal : InputDerivative::kPhy);
}

std::vector<SearchBest> search_counterexamples(const NetSpec& spec, const NetWeights& weights, const StateBox& box,
                                               HistoryClaim claim, const std::vector<SearchTarget>& targets,
                                               int samples, std::uint64_t seed,
                                               std::chrono::steady_clock::time_point deadline) {
  const int n = spec.history_length();
  const auto un = static_cast<std::size_t>(n);
  Generator gen(box, claim, n, seed ^ 0x5eedc0de);
  const auto count = static_cast<std::size_t>(std::max(samples, 1));
  std::vector<CfState> windows(count * un);
  draw_windows(gen, count, n, windows);

  // One batch per derivative kind serves every target of that kind.
  Eigen::MatrixXd d[2];
  for (const auto& t : targets)
    if (d[t.derivative].size() == 0) d[t.derivative] = window_derivatives(spec, weights, windows, t.derivative);

  std::vector<SearchBest> best(targets.size());
  for (std::size_t ti = 0; ti < targets.size(); ++ti) {
    const SearchTarget t = targets[ti];
    const Eigen::MatrixXd& dd = d[t.derivative];
    auto viol = [&](std::size_t i) { return violation(t.direction, dd(static_cast<Eigen::Index>(i), t.direction)); };
    // Physical histories first: a counterexample a car could drive into is the more telling one.
    // Arbitrary rows (kAny only) are tried when the physical ones do not violate.
    for (const bool physical_only : {true, false}) {
      std::vector<std::size_t> order;
      for (std::size_t i = 0; i < count; ++i)
        if (!physical_only || gen.physical(static_cast<int>(i))) order.push_back(i);
      if (order.empty()) continue;
      const std::size_t keep = std::min<std::size_t>(kRefineKeep, order.size());
      std::partial_sort(order.begin(), order.begin() + static_cast<std::ptrdiff_t>(keep), order.end(),
                        [&](std::size_t a, std::size_t b) { return viol(a) > viol(b); });
      // Local random search around the worst few, shrinking the step each round.
      std::vector<CfState> cand(keep * un), trial(keep * kRefineTries * un);
      std::vector<double> cand_v(keep), cand_d(keep);
      for (std::size_t k = 0; k < keep; ++k) {
        std::copy_n(&windows[order[k] * un], un, &cand[k * un]);
        cand_v[k] = viol(order[k]);
        cand_d[k] = dd(static_cast<Eigen::Index>(order[k]), t.direction);
      }
      double sigma = 0.05;
      for (int round = 0; round < kRefineRounds && std::chrono::steady_clock::now() < deadline; ++round) {
        for (std::size_t k = 0; k < keep; ++k)
          for (int m = 0; m < kRefineTries; ++m)
            gen.perturb(&cand[k * un], sigma, !physical_only,
                        &trial[(k * kRefineTries + static_cast<std::size_t>(m)) * un]);
        const Eigen::MatrixXd td = window_derivatives(spec, weights, trial, t.derivative);
        for (std::size_t k = 0; k < keep; ++k)
          for (int m = 0; m < kRefineTries; ++m) {
            const std::size_t idx = k * kRefineTries + static_cast<std::size_t>(m);
            const double dv = td(static_cast<Eigen::Index>(idx), t.direction), v = violation(t.direction, dv);
            if (v > cand_v[k]) {
              cand_v[k] = v;
              cand_d[k] = dv;
              std::copy_n(&trial[idx * un], un, &cand[k * un]);
            }
          }
        sigma *= 0.7;
      }
      const auto k = static_cast<std::size_t>(std::max_element(cand_v.begin(), cand_v.end()) - cand_v.begin());
      if (cand_v[k] > best[ti].violation) {
        best[ti].violation = cand_v[k];
        best[ti].derivative = cand_d[k];
        best[ti].window.assign(cand.begin() + static_cast<std::ptrdiff_t>(k * un),
                               cand.begin() + static_cast<std::ptrdiff_t>((k + 1) * un));
      }
      if (best[ti].violation > kViolationTol) break;
    }
  }
  return best;
}

}  // namespace racer
