#include "certify/certify.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <queue>

#include "certify/counterexample_search.h"
#include "certify/net_bounds.h"
#include "common/error.h"
#include "models/ovrv.h"
#include "runtime/net_model.h"
#include "train/net_loss.h"

namespace racer {
namespace {

using Clock = std::chrono::steady_clock;

constexpr const char* kConstraintNames[3] = {"da/dv<=0", "da/ds>=0", "da/dr>=0"};
constexpr const char* kDerivativeNames[2] = {"total", "phy"};
constexpr double kFdStep = 1e-3;  // physical units; the network varies on the scale of its stds

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

std::vector<int> requested_derivatives(DerivativeSet s) {
  if (s == DerivativeSet::kTotal) return {kTotalDerivative};
  if (s == DerivativeSet::kPhy) return {kPhyDerivative};
  return {kTotalDerivative, kPhyDerivative};
}

void check_options(const CertifyOptions& o) {
  for (std::size_t k = 0; k < 3; ++k)
    if (!(std::isfinite(o.box.lo[k]) && std::isfinite(o.box.hi[k]) && o.box.lo[k] <= o.box.hi[k]))
      throw InputError("", 0, "--box", "box '" + format_state_box(o.box) + "' has an empty or non-finite range");
  if (!(o.budget_s > 0) || !std::isfinite(o.budget_s))
    throw InputError("", 0, "--budget", "must be a positive number of seconds");
  if (o.max_boxes < 1) throw InputError("", 0, "--max-boxes", "must be >= 1");
  if (o.search_samples < 1 || o.search_samples > 1000000) throw InputError("", 0, "--samples", "must be 1..1000000");
}

std::string claim_text(const CertifyOptions& o, bool memoryless) {
  std::string c = "for every current state in the box " + format_state_box(o.box);
  if (memoryless) {
    c += " (the model reads the current state only, so histories do not matter)";
  } else if (o.history == HistoryClaim::kAny) {
    c += " and EVERY history (any past window rows, physical or not, inside the box or not)";
  } else {
    c += " and every history whose rows all lie in the box (s, v, r in range, leader speed v + r)";
  }
  return c + ": 'total' differentiates w.r.t. the current state (X_phy and the window's current row, "
             "history fixed), 'phy' w.r.t. X_phy alone; v moves at fixed r, r at fixed v";
}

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
    const auto n = window.size();
    NetBatch batch;
    batch.seq.resize(2, static_cast<Eigen::Index>(n) * NetSpec::kSeqFeatures);
    batch.phy.resize(2, NetSpec::kPhyFeatures);
    for (int b = 0; b < 2; ++b) {
      for (std::size_t k = 0; k < n; ++k) {
        const auto col = static_cast<Eigen::Index>(k) * NetSpec::kSeqFeatures;
        batch.seq(b, col) = window[k].s;
        batch.seq(b, col + 1) = window[k].v;
        batch.seq(b, col + 2) = window[k].vl;
        batch.seq(b, col + 3) = window[k].r();
      }
      const CfState& c = window.back();
      batch.phy(b, 0) = c.v;
      batch.phy(b, 1) = c.s;
      batch.phy(b, 2) = c.r();
      const int feature = direction == 0 ? 0 : direction == 1 ? 1 : 2;  // X_phy is (v, s, r)
      batch.phy(b, feature) += b == 0 ? kFdStep : -kFdStep;
    }
    const Eigen::VectorXd a = net_predict(net->spec(), net->weights(), batch);
    return (a(0) - a(1)) / (2 * kFdStep);
  }
  *method = "central difference of the runtime model's acceleration with the current state moved, step 1e-3";
  const auto plus = moved(kFdStep), minus = moved(-kFdStep);
  return (model.acceleration(plus) - model.acceleration(minus)) / (2 * kFdStep);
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

std::vector<ConstraintVerdict> blank_verdicts(const std::vector<int>& derivs) {
  std::vector<ConstraintVerdict> v;
  for (int d : derivs)
    for (int j = 0; j < 3; ++j) {
      ConstraintVerdict c;
      c.constraint = kConstraintNames[j];
      c.derivative = kDerivativeNames[d];
      v.push_back(c);
    }
  return v;
}

// OVRV: a = k1 (s - eta - tau v) + k2 r, so the derivatives are constants (both kinds alike).
CertifyReport certify_ovrv(const OvrvModel& m, const CertifyOptions& o, Clock::time_point t0) {
  CertifyReport rep;
  rep.kind = m.kind();
  rep.options = o;
  rep.claim = claim_text(o, true);
  const auto& p = m.params();
  const double d[3] = {-p.k1 * p.tau, p.k1, p.k2};  // v, s, r
  const auto derivs = requested_derivatives(o.derivatives);
  rep.verdicts = blank_verdicts(derivs);
  CfState centre;
  centre.s = 0.5 * (o.box.lo[0] + o.box.hi[0]);
  centre.v = 0.5 * (o.box.lo[1] + o.box.hi[1]);
  centre.vl = centre.v + 0.5 * (o.box.lo[2] + o.box.hi[2]);
  for (std::size_t i = 0; i < rep.verdicts.size(); ++i) {
    auto& v = rep.verdicts[i];
    const int j = static_cast<int>(i % 3);
    const double excess = violation(j, d[j]);
    v.bound = d[j];
    v.box_bound = d[j];
    v.centre_bound = d[j];
    v.boxes = 1;
    if (excess <= 0) {
      v.status = ConstraintVerdict::kProved;
      v.proved_fraction = 1;
    } else {
      v.proved_fraction = 0;
      v.bound = std::numeric_limits<double>::quiet_NaN();
      if (excess > kViolationTol) {
        v.status = ConstraintVerdict::kRefuted;
        v.counterexample = make_counterexample(m, {centre}, j, derivs[i / 3], d[j]);
      }
    }
    v.seconds = seconds_since(t0);
  }
  rep.boxes = 1;
  rep.seconds = seconds_since(t0);
  return rep;
}

// ---- networks: branch-and-bound over the (s, v, r) box ----

struct Node {
  StateBox box;
  std::array<double, 6> excess{};   // > 0: the constraint may fail somewhere in the box
  std::array<double, 6> certain{};  // > 0: it fails everywhere in the box
  unsigned open = 0;                // problems still undecided in this box (bit p)
  double priority = 0;
};

struct ProblemState {
  int derivative = 0, direction = 0;
  double proved_volume = 0;
  double proved_worst = -std::numeric_limits<double>::infinity();  // max excess over proved leaves
  double box_worst = -std::numeric_limits<double>::infinity();     // max excess over all leaves
  bool unresolved = false;  // some leaf is open or violating at the end
  bool refuted = false;
  std::size_t boxes = 0, open_nodes = 0;
  double seconds = -1;  // when decided
  std::optional<Counterexample> ce;
};

class BranchAndBound {
 public:
  BranchAndBound(const NetModel& net, const CertifyOptions& o, std::vector<ProblemState>& problems,
                 Clock::time_point t0, NetBounder& bounder)
      : net_(net), o_(o), p_(problems), t0_(t0), bounder_(bounder) {
    for (std::size_t k = 0; k < 3; ++k) width_[k] = o.box.hi[k] - o.box.lo[k];
  }

  std::size_t run() {
    const unsigned all = (1u << p_.size()) - 1;
    Node root = evaluate(o_.box);
    classify(root, all);
    push_or_finish(std::move(root));
    const Clock::time_point deadline = t0_ + std::chrono::duration_cast<Clock::duration>(
                                                  std::chrono::duration<double>(o_.budget_s));
    double next_report = 0;
    while (!queue_.empty() && boxes_ < o_.max_boxes && Clock::now() < deadline) {
      Node n = queue_.top();
      queue_.pop();
      for (std::size_t p = 0; p < p_.size(); ++p)
        if (n.open & (1u << p)) close_open(p);
      if ((n.open & active()) == 0) {
        finish_leaf(n);
        continue;
      }
      // Split the widest coordinate relative to the original box.
      std::size_t dim = 0;
      double best = -1;
      for (std::size_t k = 0; k < 3; ++k) {
        if (width_[k] <= 0) continue;
        const double rel = (n.box.hi[k] - n.box.lo[k]) / width_[k];
        if (rel > best) {
          best = rel;
          dim = k;
        }
      }
      const double mid = 0.5 * (n.box.lo[dim] + n.box.hi[dim]);
      if (best <= 0 || !(mid > n.box.lo[dim] && mid < n.box.hi[dim])) {
        finish_leaf(n);  // cannot be split further in double precision
        continue;
      }
      StateBox halves[2] = {n.box, n.box};
      halves[0].hi[dim] = mid;
      halves[1].lo[dim] = mid;
      for (const StateBox& h : halves) {
        if (boxes_ >= o_.max_boxes) {
          // Out of boxes mid-split: the unsplit parent remains the leaf for its open problems.
          Node rest = n;
          rest.box = h;
          finish_leaf(rest);
          continue;
        }
        Node child = evaluate(h);
        classify(child, n.open);
        push_or_finish(std::move(child));
      }
      if (o_.progress && seconds_since(t0_) >= next_report) {
        next_report = seconds_since(t0_) + 0.25;
        CertifyProgress pr;
        pr.boxes = boxes_;
        pr.open = queue_.size();
        pr.seconds = seconds_since(t0_);
        for (const auto& ps : p_) pr.open_constraints += (!ps.refuted && ps.open_nodes > 0) ? 1 : 0;
        o_.progress(pr);
      }
    }
    while (!queue_.empty()) {
      Node n = queue_.top();
      queue_.pop();
      for (std::size_t p = 0; p < p_.size(); ++p)
        if (n.open & (1u << p)) close_open(p);
      finish_leaf(n);
    }
    return boxes_;
  }

 private:
  struct ByPriority {
    bool operator()(const Node& a, const Node& b) const { return a.priority < b.priority; }
  };

  unsigned active() const {
    unsigned m = 0;
    for (std::size_t p = 0; p < p_.size(); ++p)
      if (!p_[p].refuted) m |= 1u << p;
    return m;
  }

  double volume(const StateBox& b) const {
    double v = 1;
    for (std::size_t k = 0; k < 3; ++k)
      if (width_[k] > 0) v *= (b.hi[k] - b.lo[k]) / width_[k];
    return v;
  }

  Node evaluate(const StateBox& b) {
    ++boxes_;
    Node n;
    n.box = b;
    const NetDerivativeBounds nb = bounder_.bounds(b);
    for (std::size_t p = 0; p < p_.size(); ++p) {
      const iv::Interval d = nb.d[static_cast<std::size_t>(p_[p].derivative)][static_cast<std::size_t>(p_[p].direction)];
      // NaN bounds (cannot happen for a validated net) would count as undecided, never as proved.
      n.excess[p] = p_[p].direction == 0 ? d.hi : -d.lo;
      n.certain[p] = p_[p].direction == 0 ? d.lo : -d.hi;
      if (std::isnan(n.excess[p])) n.excess[p] = std::numeric_limits<double>::infinity();
    }
    return n;
  }

  // Decides the problems in `mask` for this box where its bounds decide them.
  void classify(Node& n, unsigned mask) {
    for (std::size_t p = 0; p < p_.size(); ++p) {
      if (!(mask & (1u << p))) continue;
      ProblemState& ps = p_[p];
      ++ps.boxes;
      // Decided here unless other boxes are still open for it (then close_open sets the time).
      if (!ps.refuted && ps.open_nodes == 0) ps.seconds = seconds_since(t0_);
      if (n.excess[p] <= 0) {
        ps.proved_volume += volume(n.box);
        ps.proved_worst = std::max(ps.proved_worst, n.excess[p]);
        ps.box_worst = std::max(ps.box_worst, n.excess[p]);
      } else if (n.certain[p] > 0) {
        ps.box_worst = std::max(ps.box_worst, n.excess[p]);
        ps.unresolved = true;
        if (!ps.refuted) refute_from_box(ps, n.box);
      } else {
        n.open |= 1u << p;
      }
    }
  }

  // Every state of the box violates under every history of the claim: the centre with a
  // stationary history (admissible for both claims) is a counterexample; the autodiff confirms it.
  void refute_from_box(ProblemState& ps, const StateBox& b) {
    CfState c;
    c.s = 0.5 * (b.lo[0] + b.hi[0]);
    c.v = 0.5 * (b.lo[1] + b.hi[1]);
    c.vl = c.v + 0.5 * (b.lo[2] + b.hi[2]);
    std::vector<CfState> window(static_cast<std::size_t>(net_.history_length()), c);
    const Eigen::MatrixXd d = window_derivatives(net_.spec(), net_.weights(), window, ps.derivative);
    const double exact = d(0, ps.direction);
    if (violation(ps.direction, exact) > kViolationTol) {
      // Refuted only when the finite difference of the runtime model confirms the autodiff too.
      Counterexample ce = make_counterexample(net_, window, ps.direction, ps.derivative, exact);
      if (!ce.fd_agrees) return;
      ps.refuted = true;
      ps.seconds = seconds_since(t0_);
      ps.ce = std::move(ce);
    }
  }

  void push_or_finish(Node n) {
    if ((n.open & active()) == 0) {
      finish_leaf(n);
      return;
    }
    n.priority = -std::numeric_limits<double>::infinity();
    for (std::size_t p = 0; p < p_.size(); ++p)
      if ((n.open & active()) & (1u << p)) {
        n.priority = std::max(n.priority, n.excess[p]);
        ++p_[p].open_nodes;
      }
    queue_.push(std::move(n));
  }

  // A problem's queued box left the queue; when none is left it is decided.
  void close_open(std::size_t p) {
    ProblemState& ps = p_[p];
    if (ps.refuted || ps.open_nodes == 0) return;
    // The last time this reaches 0 is when the problem was decided (no child reopens it after).
    if (--ps.open_nodes == 0) ps.seconds = seconds_since(t0_);
  }

  // The box stays a leaf for its open problems: they remain undecided there.
  void finish_leaf(const Node& n) {
    for (std::size_t p = 0; p < p_.size(); ++p)
      if (n.open & (1u << p)) {
        p_[p].unresolved = true;
        p_[p].box_worst = std::max(p_[p].box_worst, n.excess[p]);
      }
  }

  const NetModel& net_;
  const CertifyOptions& o_;
  std::vector<ProblemState>& p_;
  Clock::time_point t0_;
  NetBounder& bounder_;
  std::array<double, 3> width_{};
  std::size_t boxes_ = 0;
  std::priority_queue<Node, std::vector<Node>, ByPriority> queue_;
};

CertifyReport certify_net(const NetModel& net, const CertifyOptions& o, Clock::time_point t0) {
  CertifyReport rep;
  rep.kind = net.kind();
  rep.options = o;
  rep.claim = claim_text(o, false);
  if (net.spec().seq_increments) {
    rep.claim += "; this network's LSTM reads the changes between window rows, so 'phy' is also the "
                 "derivative w.r.t. a persistent change of state (every row moved alike, history of changes fixed)";
  }
  if (net.spec().streaming) {
    rep.claim += "; this network streams (its LSTM state is carried from step to step and reads only past "
                 "states), so 'every history' is every LSTM state: any last-layer h with |h| <= 1";
  }
  const auto derivs = requested_derivatives(o.derivatives);
  // The root box's bounds first: what they already prove needs no counterexample search (a net
  // rational by construction is then certified in milliseconds). The history bounds are computed
  // once, here, and serve every box.
  NetBounder root_bounder(net.spec(), net.weights(), o.history, o.box);
  const NetDerivativeBounds root = root_bounder.bounds(o.box);
  StateBox centre;
  for (std::size_t k = 0; k < 3; ++k) centre.lo[k] = centre.hi[k] = 0.5 * (o.box.lo[k] + o.box.hi[k]);
  const NetDerivativeBounds at_centre = root_bounder.bounds(centre);
  std::vector<ProblemState> problems;
  std::vector<SearchTarget> targets;
  std::vector<std::size_t> target_problem;
  for (int d : derivs)
    for (int j = 0; j < 3; ++j) {
      ProblemState ps;
      ps.derivative = d;
      ps.direction = j;
      const iv::Interval b = root.d[static_cast<std::size_t>(d)][static_cast<std::size_t>(j)];
      if ((j == 0 ? b.hi : -b.lo) > 0) {
        targets.push_back({d, j});
        target_problem.push_back(problems.size());
      }
      problems.push_back(ps);
    }

  // Counterexample search first (at most 30% of the budget), so a violation is found fast.
  const auto search_deadline =
      t0 + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(0.3 * o.budget_s));
  const auto found = targets.empty() ? std::vector<SearchBest>{}
                                     : search_counterexamples(net.spec(), net.weights(), o.box, o.history, targets,
                                                              o.search_samples, o.seed, search_deadline);
  for (std::size_t t = 0; t < targets.size(); ++t)
    if (found[t].violation > kViolationTol) {
      ProblemState& ps = problems[target_problem[t]];
      // Refuted only when the finite difference of the runtime model confirms the autodiff too (a
      // near-flat direction could otherwise be "refuted" by rounding); else the search goes on.
      Counterexample ce = make_counterexample(net, found[t].window, ps.direction, ps.derivative, found[t].derivative);
      if (!ce.fd_agrees) continue;
      ps.refuted = true;
      ps.seconds = seconds_since(t0);
      ps.ce = std::move(ce);
    }

  BranchAndBound bb(net, o, problems, t0, root_bounder);
  rep.boxes = bb.run();
  rep.seconds = seconds_since(t0);

  rep.verdicts = blank_verdicts(derivs);
  for (std::size_t p = 0; p < problems.size(); ++p) {
    const ProblemState& ps = problems[p];
    ConstraintVerdict& v = rep.verdicts[p];
    const double sign = ps.direction == 0 ? 1.0 : -1.0;  // excess -> derivative bound
    v.bound = ps.proved_volume > 0 ? sign * ps.proved_worst : std::numeric_limits<double>::quiet_NaN();
    v.box_bound = sign * ps.box_worst;
    const iv::Interval cb =
        at_centre.d[static_cast<std::size_t>(ps.derivative)][static_cast<std::size_t>(ps.direction)];
    v.centre_bound = ps.direction == 0 ? cb.hi : cb.lo;
    v.proved_fraction = std::min(1.0, ps.proved_volume);
    v.boxes = ps.boxes;
    v.counterexample = ps.ce;
    if (ps.refuted) {
      v.status = ConstraintVerdict::kRefuted;
    } else if (!ps.unresolved) {
      v.status = ConstraintVerdict::kProved;
      v.proved_fraction = 1;
    } else {
      v.status = ConstraintVerdict::kUnknown;
    }
    v.seconds = ps.seconds >= 0 ? ps.seconds : rep.seconds;
  }
  return rep;
}

nlohmann::json num(double x) { return std::isfinite(x) ? nlohmann::json(x) : nlohmann::json(nullptr); }

}  // namespace

const char* to_string(ConstraintVerdict::Status s) {
  switch (s) {
    case ConstraintVerdict::kProved: return "proved";
    case ConstraintVerdict::kRefuted: return "refuted";
    case ConstraintVerdict::kUnknown: break;
  }
  return "unknown";
}

bool CertifyReport::all_proved() const {
  return std::all_of(verdicts.begin(), verdicts.end(),
                     [](const ConstraintVerdict& v) { return v.status == ConstraintVerdict::kProved; });
}

bool CertifyReport::any_refuted() const {
  return std::any_of(verdicts.begin(), verdicts.end(),
                     [](const ConstraintVerdict& v) { return v.status == ConstraintVerdict::kRefuted; });
}

nlohmann::json CertifyReport::to_json() const {
  using nlohmann::json;
  const auto& b = options.box;
  json vs = json::array();
  for (const auto& v : verdicts) {
    json j = {{"constraint", v.constraint},
              {"derivative", v.derivative},
              {"status", to_string(v.status)},
              {"bound", num(v.bound)},
              {"box_bound", num(v.box_bound)},
              {"centre_bound", num(v.centre_bound)},
              {"proved_fraction", v.proved_fraction},
              {"boxes", v.boxes},
              {"seconds", v.seconds}};
    if (v.counterexample) {
      const auto& c = *v.counterexample;
      json rows = json::array();
      for (const auto& r : c.window) rows.push_back({r[0], r[1], r[2]});
      j["counterexample"] = {{"s", c.s},
                             {"v", c.v},
                             {"r", c.r},
                             {"window", rows},
                             {"window_columns", {"s", "v", "vl"}},
                             {"derivative", c.derivative},
                             {"fd_derivative", c.fd_derivative},
                             {"fd_method", c.fd_method},
                             {"fd_agrees", c.fd_agrees}};
    } else {
      j["counterexample"] = nullptr;
    }
    vs.push_back(std::move(j));
  }
  const char* derivs = options.derivatives == DerivativeSet::kBoth    ? "both"
                       : options.derivatives == DerivativeSet::kTotal ? "total"
                                                                       : "phy";
  return {{"kind", kind},
          {"box", {{"s", {b.lo[0], b.hi[0]}}, {"v", {b.lo[1], b.hi[1]}}, {"r", {b.lo[2], b.hi[2]}}}},
          {"history", options.history == HistoryClaim::kAny ? "any" : "box"},
          {"derivatives", derivs},
          {"claim", claim},
          {"budget_s", options.budget_s},
          {"max_boxes", options.max_boxes},
          {"seed", options.seed},
          {"search_samples", options.search_samples},
          {"violation_tolerance", kViolationTol},
          {"boxes", boxes},
          {"seconds", seconds},
          {"all_proved", all_proved()},
          {"verdicts", vs}};
}

CertifyReport certify(const CarFollowingModel& model, const CertifyOptions& o) {
  const auto t0 = Clock::now();
  if (const auto* net = dynamic_cast<const NetModel*>(&model)) {
    check_options(o);
    // The finite differences that confirm a counterexample need the double reference: fp32 rounding
    // (~1e-7 m/s^2) over a 1e-3 step would put ~1e-4 of noise into the derivative.
    const NetModel reference(net->kind(), net->spec(), net->weights(), NetPrecision::kDouble);
    return certify_net(reference, o, t0);
  }
  if (const auto* ovrv = dynamic_cast<const OvrvModel*>(&model)) {
    check_options(o);
    return certify_ovrv(*ovrv, o, t0);
  }
  throw InputError("", 0, "model",
                   "certify supports ovrv and network models (nn, pinn, racer, ...), not '" + model.kind() + "'");
}

}  // namespace racer
